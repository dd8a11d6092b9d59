"""The water between simulated Nanomodems: air time, propagation, half duplex, collisions, loss.

Timing follows the Nanomodem v3.2 user guide figures (hardware.md section 7): an n-byte data packet
occupies the sender for 0.105 + (n + 16) * 0.0125 s, a ping or acknowledgement 0.105 s, and reaches
a receiver d / c later. A modem that is transmitting hears nothing; two packets overlapping at a
receiver destroy each other. Faults: ``add_silence`` windows in which the water carries nothing (a
packet in the water at any moment of one, from its first bit leaving the sender to its last bit
reaching a receiver, is lost there), and ``abort`` for a sender that loses power mid-packet (no
receiver gets that packet). Time comes from the scheduler and clock handed in (no threads).
"""

import functools
import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal, Protocol

import numpy as np

PacketKind = Literal["broadcast", "unicast", "unicast_ack", "ping", "ack", "voltage_request"]
Scheduler = Callable[[float, Callable[[], None]], object]
"""``schedule(at_s, callback)``, e.g. ``loop.call_at``; the return value is ignored."""

SHORT_PACKET_AIR_TIME_S = 0.105
_SHORT_KINDS = frozenset({"ping", "ack", "voltage_request"})
_HISTORY_S = 5.0
"""How long finished transmissions are kept for collision checks (well above the 1.1 s maximum)."""


def packet_air_time_s(kind: PacketKind, payload_n: int) -> float:
    """Air time of one packet, s: 0.105 for ping/ack packets, 0.105 + (n + 16) * 0.0125 for data."""
    if kind in _SHORT_KINDS:
        return SHORT_PACKET_AIR_TIME_S
    return 0.105 + (payload_n + 16) * 0.0125


@dataclass(frozen=True)
class AcousticPacket:
    """What one modem puts in the water."""

    kind: PacketKind
    src: int
    dst: int | None
    payload: bytes = b""


class ChannelNode(Protocol):
    """A modem attached to the channel."""

    @property
    def address(self) -> int: ...

    def position(self) -> np.ndarray:
        """Transducer position, m, 3-vector in the pool frame."""
        ...

    def on_packet(self, packet: AcousticPacket, corrupted_n: int) -> None:
        """A packet arrived intact in timing (``corrupted_n`` payload bytes were flipped)."""
        ...


@dataclass
class ChannelStats:
    """Counters; delivered/lost/collided count per receiving modem, not per transmission."""

    sent: int = 0
    delivered: int = 0
    lost: int = 0
    """Random loss or out of range."""
    collided: int = 0
    """Overlapped another packet at the receiver, or the receiver was transmitting (half duplex)."""
    airtime_s: float = 0.0
    airtime_by_sender: dict[int, float] = field(default_factory=dict)
    """Air time per sending modem address, s."""


@dataclass(frozen=True)
class Transmission:
    """One packet in the water, for the record and for collision checks."""

    sender: int
    packet: AcousticPacket
    start_s: float
    end_s: float


@dataclass
class _Arrival:
    sent_s: float
    start_s: float
    end_s: float
    tx_id: int
    flight_s: float


@dataclass
class _NodeState:
    node: ChannelNode
    transmit_intervals: deque[tuple[float, float, int]] = field(default_factory=deque)
    """(start_s, end_s, tx_id) of its own transmissions."""
    arrivals: list[_Arrival] = field(default_factory=list)


class AcousticChannel:
    """One body of water shared by any number of modems."""

    def __init__(
        self,
        rng: np.random.Generator,
        schedule: Scheduler,
        now_s: Callable[[], float],
        *,
        loss: float = 0.0,
        corrupt: float = 0.0,
        sound_speed_mps: float = 1500.0,
        range_m: float | None = None,
    ) -> None:
        if not 0.0 <= loss <= 1.0 or not 0.0 <= corrupt <= 1.0:
            raise ValueError(f"loss and corrupt must be 0..1, got loss={loss} corrupt={corrupt}")
        self._rng = rng
        self.schedule = schedule
        self.now_s = now_s
        self.loss = loss
        self.corrupt = corrupt
        self.sound_speed_mps = sound_speed_mps
        self.range_m = range_m
        self.stats = ChannelStats()
        self.log: deque[Transmission] = deque(maxlen=1000)
        """The most recent transmissions, oldest first."""
        self._nodes: dict[int, _NodeState] = {}
        self._next_tx_id = 0
        self._silences: list[tuple[float, float]] = []
        self._aborted: set[int] = set()
        self._delivering: _Arrival | None = None

    def attach(self, node: ChannelNode) -> None:
        """Put a modem in the water."""
        self._nodes[id(node)] = _NodeState(node)

    def detach(self, node: ChannelNode) -> None:
        """Take a modem out of the water; packets on their way to it are dropped."""
        self._nodes.pop(id(node), None)

    def add_silence(self, start_s: float, duration_s: float) -> None:
        """Lose every packet in the water during [start_s, start_s + duration_s), s."""
        start, duration = float(start_s), float(duration_s)
        if not (math.isfinite(start) and math.isfinite(duration) and duration >= 0.0):
            raise ValueError(
                f"silence from {start_s!r} s for {duration_s!r} s must be finite, duration >= 0"
            )
        if duration > 0.0:  # an empty window loses nothing
            self._silences.append((start, start + duration))

    def abort(self, node: ChannelNode) -> None:
        """``node`` stops transmitting now (it lost power): nobody receives the packet cut short."""
        state = self._state(node)
        now = self.now_s()
        for i, (start, end, tx_id) in enumerate(state.transmit_intervals):
            if start <= now < end:
                state.transmit_intervals[i] = (start, now, tx_id)
                self._aborted.add(tx_id)

    def is_transmitting(self, node: ChannelNode) -> bool:
        """True while ``node`` has a packet leaving its transducer."""
        now = self.now_s()
        return any(s <= now < e for s, e, _ in self._state(node).transmit_intervals)

    def distance_m(self, a: ChannelNode, b: ChannelNode) -> float:
        """True distance between two transducers, m."""
        return float(np.linalg.norm(np.asarray(a.position()) - np.asarray(b.position())))

    def delivery_flight_s(self) -> float:
        """Propagation time of the packet being handed to a node now, s (only inside on_packet).

        Distance from the sender's transducer, where it was when the packet left, to the
        receiver's, over the sound speed: what a modem times a range by. RuntimeError outside a
        delivery.
        """
        if self._delivering is None:
            raise RuntimeError("AcousticChannel.delivery_flight_s: no packet is being delivered")
        return self._delivering.flight_s

    def transmit(self, sender: ChannelNode, packet: AcousticPacket) -> float:
        """Send a packet now; returns the time its last bit leaves the sender, s."""
        state = self._state(sender)
        if self.is_transmitting(sender):
            raise RuntimeError(f"modem {sender.address:03d} is already transmitting")
        start = self.now_s()
        air = packet_air_time_s(packet.kind, len(packet.payload))
        end = start + air
        tx_id = self._next_tx_id
        self._next_tx_id += 1
        state.transmit_intervals.append((start, end, tx_id))
        self.log.append(Transmission(sender.address, packet, start, end))
        self.stats.sent += 1
        self.stats.airtime_s += air
        by_sender = self.stats.airtime_by_sender
        by_sender[sender.address] = by_sender.get(sender.address, 0.0) + air
        self._prune(start)
        for key, receiver in self._nodes.items():
            if receiver.node is sender:
                continue
            distance = self.distance_m(sender, receiver.node)
            if self.range_m is not None and distance > self.range_m:
                self.stats.lost += 1
                continue
            delay = distance / self.sound_speed_mps
            arrival = _Arrival(start, start + delay, end + delay, tx_id, delay)
            receiver.arrivals.append(arrival)
            self.schedule(arrival.end_s, functools.partial(self._deliver, key, arrival, packet))
        return end

    def _state(self, node: ChannelNode) -> _NodeState:
        try:
            return self._nodes[id(node)]
        except KeyError:
            raise RuntimeError(f"modem {node.address:03d} is not attached to the channel") from None

    def _prune(self, now_s: float) -> None:
        horizon = now_s - _HISTORY_S
        for state in self._nodes.values():
            while state.transmit_intervals and state.transmit_intervals[0][1] < horizon:
                state.transmit_intervals.popleft()
            state.arrivals = [a for a in state.arrivals if a.end_s >= horizon]

    def _deliver(self, key: int, arrival: _Arrival, packet: AcousticPacket) -> None:
        receiver = self._nodes.get(key)
        if receiver is None:
            return
        if self._silenced(arrival) or arrival.tx_id in self._aborted:
            self.stats.lost += 1
            return
        overlapped = any(
            other.tx_id != arrival.tx_id
            and other.start_s < arrival.end_s
            and other.end_s > arrival.start_s
            and not self._silenced(other)
            for other in receiver.arrivals
        )
        deafened = any(
            s < arrival.end_s and e > arrival.start_s for s, e, _ in receiver.transmit_intervals
        )
        if overlapped or deafened:
            self.stats.collided += 1
            return
        if self.loss > 0.0 and self._rng.random() < self.loss:
            self.stats.lost += 1
            return
        payload, corrupted_n = self._corrupt(packet.payload)
        self.stats.delivered += 1
        delivered = (
            packet
            if corrupted_n == 0
            else AcousticPacket(packet.kind, packet.src, packet.dst, payload)
        )
        outer, self._delivering = self._delivering, arrival
        try:
            receiver.node.on_packet(delivered, corrupted_n)
        finally:
            self._delivering = outer

    def _silenced(self, arrival: _Arrival) -> bool:
        return any(s < arrival.end_s and e > arrival.sent_s for s, e in self._silences)

    def _corrupt(self, payload: bytes) -> tuple[bytes, int]:
        if self.corrupt <= 0.0 or not payload:
            return payload, 0
        hit = self._rng.random(len(payload)) < self.corrupt
        if not hit.any():
            return payload, 0
        data = np.frombuffer(payload, dtype=np.uint8).copy()
        # XOR with a non-zero byte so every hit really changes the byte.
        data[hit] ^= self._rng.integers(1, 256, size=int(hit.sum()), dtype=np.uint8)
        return data.tobytes(), int(hit.sum())
