"""Simulated Nanomodem v3: the modem side of its serial protocol, byte for byte, on a channel.

Part: Succorfish Nanomodem v3, Newcastle NM3 firmware ("Nanomodem v3.2 User guide", summarised in
hardware.md section 7). Commands (``$?``, ``$A``, ``$P``, ``$B``, ``$U``, ``$M``, ``$V``, ``$Q``)
must arrive complete within ~2 ms of their first byte or the modem answers ``E``. Replies end in
CR LF. Received packets are printed with their length field (``#Bxxxnn<data>``, ``#Unn<data>``);
ping and acknowledged unicast results are ``#RxxxTyyyyy`` timed from true distances, or ``#TO``
4 s after the packet left.

Simulator choices where the guide is silent: a transmit command while the modem is still sending
or waiting for a ping/ack answer gets ``E``; bytes before a ``$`` are ignored; ``$Q`` answers
``$C-`` if the last received packet had bytes corrupted by the channel, else ``$C0`` (no FEC is
modelled); with ``version`` set (newer firmware) ``$?`` appends ``R<semver>B<date>`` and received
packets carry a ``Q<lqi>D<doppler>`` addendum, Doppler always ``+000`` (not modelled).

Faults (``inject_fault``, windows [start_s, start_s + d) of event loop time, see hw_sim/faults.py):
- ``nack``: every complete command is answered ``E`` (received packets are still printed, and
  acknowledged unicasts and pings still answered over the water).
- ``stuck``: the firmware hangs: input is swallowed, nothing is printed, nothing is heard or
  answered on the water; a packet already leaving the transducer finishes.
- ``garbage``: random bytes are interleaved into the output (after each byte, one in
  ``GARBAGE_BYTE_P``), from the Generator handed in as ``rng``.
- ``reset``: the modem reboots at start_s: unread output, a half-received command, a ping or ack
  wait and a packet in the water are dropped; silent and deaf for d; then default state (the
  address is kept: it is in non-volatile memory).
- ``gone``: the modem and its USB serial adapter lose power: as ``reset``, and the host's handle
  dies. Reads and writes raise serial.SerialException as pyserial does for a vanished USB port,
  and an open (``set_listener(callable)``) raises it while the device is gone; after d the modem
  is back, but only a new open gets its output (what it prints before that is lost).
"""

import errno
import logging
from collections.abc import Callable

import numpy as np
import serial  # type: ignore[import-untyped]  # pyserial ships no type hints

from hw_sim.acoustic import AcousticChannel, AcousticPacket, PacketKind, packet_air_time_s
from hw_sim.faults import FaultKind, FaultTimeline, make_fault

_log = logging.getLogger(__name__)

COMMAND_TIMEOUT_S = 0.002
"""A command must be complete this long after its first byte."""
RESULT_TIMEOUT_S = 4.0
"""Ping / acknowledged unicast: ``#TO`` this long after the packet left without an answer."""
RANGE_TICK_S = 3.125e-5
"""One count of the reported time of flight (32 kHz counter)."""
GARBAGE_BYTE_P = 0.2
"""Under a ``garbage`` fault, the chance that a random byte follows each byte sent to the host."""
_BUILD_DATE = "2021-05-26T09:23:46"
_DIGITS = frozenset(b"0123456789")
_SILENT_KINDS: tuple[FaultKind, ...] = ("stuck", "reset", "gone")
# pyserial's messages (serialposix) for a USB serial device that vanished under an open port.
_WRITE_LOST = "write failed: [Errno 5] Input/output error"
_READ_LOST = (
    "device reports readiness to read but returned no data "
    "(device disconnected or multiple access on port?)"
)


class SimNanomodem:
    """One simulated modem: write commands to it, read its serial output.

    In-process byte interface: ``write(data)``, ``read_available()``, ``set_listener(cb)`` (``cb()``
    is called whenever new output bytes are waiting; setting one is the host's open of the port).
    ``commands`` and ``errors_n`` are handles for tests.
    """

    def __init__(
        self,
        address: int,
        channel: AcousticChannel,
        position: Callable[[], np.ndarray],
        now_s: Callable[[], float],
        *,
        supply_v: float = 12.0,
        version: str | None = None,
        rng: np.random.Generator | None = None,
    ) -> None:
        """``rng``: draws the bytes of a ``garbage`` fault (None: such a fault is refused)."""
        if not 0 <= address <= 255:
            raise ValueError(f"SimNanomodem address must be 0..255, got {address}")
        self.address = address
        self.supply_v = supply_v
        self.version = version
        self._channel = channel
        self._position = position
        self._now_s = now_s
        self._in = bytearray()
        self._in_started_s = 0.0
        self._in_generation = 0
        self._out = bytearray()
        self._listener: Callable[[], None] | None = None
        self._busy_until_s = 0.0
        self._awaiting: tuple[int, float, int] | None = None
        """(peer address, time our packet ended, token) of the ping or acked unicast in flight."""
        self._token = 0
        self._last_corrupted_n: int | None = None
        self.commands: list[bytes] = []
        """Every complete command accepted, in order."""
        self.errors_n = 0
        self._rng = rng
        self._faults = FaultTimeline()
        self._severed = False
        """The host's handle died with a ``gone`` fault; only a new open revives the port."""
        channel.attach(self)

    # --- faults -----------------------------------------------------------------------------------

    def inject_fault(self, kind: str, start_s: float, duration_s: float) -> None:
        """Add a fault (module docstring); ValueError for an unknown kind or bad times."""
        fault = make_fault(kind, start_s, duration_s)
        if fault.kind == "hang":
            raise ValueError("SimNanomodem: hang is an I2C fault (the modem is on a serial port)")
        if fault.kind == "garbage" and self._rng is None:
            raise ValueError("SimNanomodem: a garbage fault needs the rng constructor argument")
        self._faults.add(fault)
        if fault.kind in ("reset", "gone"):
            # Power goes at start_s whether or not the host is talking to the modem then.
            self._channel.schedule(fault.start_s, self._catch_up)

    def _catch_up(self) -> None:
        for _, fault, is_start in self._faults.pop_due(self._now_s()):
            if is_start and fault.kind in ("reset", "gone"):
                self._lose_power(fault.kind == "gone")

    def _lose_power(self, gone: bool) -> None:
        self._in.clear()
        self._out.clear()
        self._awaiting = None
        self._busy_until_s = 0.0
        self._last_corrupted_n = None
        self._channel.abort(self)
        if gone:
            self._severed = True
            self._listener = None

    def _silent(self) -> bool:
        now = self._now_s()
        return any(self._faults.active(kind, now) for kind in _SILENT_KINDS)

    # --- serial side ------------------------------------------------------------------------------

    def position(self) -> np.ndarray:
        """Transducer position, m."""
        return np.asarray(self._position(), dtype=float)

    def set_listener(self, listener: Callable[[], None] | None) -> None:
        """Call ``listener()`` each time output bytes become available (None to stop).

        Raises serial.SerialException while a ``gone`` fault has the device unplugged.
        """
        self._catch_up()
        if listener is not None:
            if self._faults.active("gone", self._now_s()):
                raise serial.SerialException(
                    errno.ENOENT,
                    f"could not open port SimNanomodem {self.address:03d}: "
                    "[Errno 2] No such file or directory",
                )
            self._severed = False
        self._listener = listener

    def read_available(self) -> bytes:
        """All output bytes not read yet; serial.SerialException on a handle a ``gone`` killed."""
        self._catch_up()
        if self._severed:
            raise serial.SerialException(_READ_LOST)
        data = bytes(self._out)
        self._out.clear()
        return data

    def write(self, data: bytes) -> None:
        """Bytes from the host's TX line; serial.SerialException on a handle a ``gone`` killed."""
        self._catch_up()
        if self._severed:
            raise serial.SerialException(_WRITE_LOST)
        if self._silent():
            return
        now = self._now_s()
        if self._in and now - self._in_started_s > COMMAND_TIMEOUT_S:
            self._command_timed_out(self._in_generation)
        for b in data:
            if not self._in:
                if b != ord("$"):
                    continue
                self._in_started_s = now
                self._in_generation += 1
            self._in.append(b)
            self._try_command()
        if self._in:
            generation = self._in_generation
            self._channel.schedule(
                self._in_started_s + COMMAND_TIMEOUT_S,
                lambda: self._command_timed_out(generation),
            )

    def _emit(self, data: bytes) -> None:
        if self._severed or self._silent():
            return
        if self._faults.active("garbage", self._now_s()):
            data = self._garble(data)
        self._out += data
        if self._listener is not None:
            self._listener()

    def _garble(self, data: bytes) -> bytes:
        assert self._rng is not None  # inject_fault refuses garbage without one
        hits = self._rng.random(len(data)) < GARBAGE_BYTE_P
        noise = iter(self._rng.integers(0, 256, size=int(hits.sum()), dtype=np.uint8).tolist())
        out = bytearray()
        for byte, hit in zip(data, hits):
            out.append(byte)
            if hit:
                out.append(next(noise))
        return bytes(out)

    def _error(self) -> None:
        self.errors_n += 1
        self._emit(b"E\r\n")

    def _command_timed_out(self, generation: int) -> None:
        if self._in and generation == self._in_generation:
            _log.debug("SimNanomodem %03d: incomplete command %r timed out", self.address, self._in)
            self._in.clear()
            self._error()

    def _try_command(self) -> None:
        """Execute the buffered command once complete; reject it as soon as it cannot be valid."""
        buf = self._in
        if len(buf) < 2:
            return
        cmd = chr(buf[1])
        needed = {"?": 2, "Q": 2, "A": 5, "P": 5, "V": 5, "B": 4, "U": 7, "M": 7}.get(cmd)
        if needed is None:
            self._reject()
            return
        head = bytes(buf[2:needed])
        if not all(b in _DIGITS for b in head):
            self._reject()
            return
        if cmd in "APVUM" and len(head) >= 3 and int(head[:3]) > 255:
            self._reject()
            return
        if len(buf) < needed:
            return
        if cmd in "BUM":
            payload_n = int(head[-2:])
            if not 2 <= payload_n <= 64:
                self._reject()
                return
            needed += payload_n
            if len(buf) < needed:
                return
        command = bytes(buf[:needed])
        del buf[:needed]
        if self._faults.active("nack", self._now_s()):
            self._error()
            return
        self.commands.append(command)
        self._execute(command)

    def _reject(self) -> None:
        restart = len(self._in) > 1 and self._in[-1] == ord("$")
        self._in.clear()
        self._error()
        if restart:
            # A new command began in the middle of the broken one: keep it.
            self._in.append(ord("$"))
            self._in_started_s = self._now_s()
            self._in_generation += 1

    # --- commands ---------------------------------------------------------------------------------

    def _busy(self) -> bool:
        return self._now_s() < self._busy_until_s or self._awaiting is not None

    def _execute(self, command: bytes) -> None:
        cmd = chr(command[1])
        if cmd == "?":
            self._emit(self._status_line())
        elif cmd == "A":
            self.address = int(command[2:5])
            self._emit(b"#A%03d\r\n" % self.address)
        elif cmd == "Q":
            self._emit(b"$C-\r\n" if self._last_corrupted_n else b"$C0\r\n")
        elif self._busy():
            self._error()
        elif cmd == "B":
            self._emit(command[:4] + b"\r\n")
            self._send(AcousticPacket("broadcast", self.address, None, command[4:]))
        elif cmd in "UM":
            dst = int(command[2:5])
            self._emit(command[:7] + b"\r\n")
            kind: PacketKind = "unicast" if cmd == "U" else "unicast_ack"
            end = self._send(AcousticPacket(kind, self.address, dst, command[7:]))
            if cmd == "M":
                self._await_answer(dst, end)
        elif cmd == "P":
            dst = int(command[2:5])
            self._emit(command + b"\r\n")
            end = self._send(AcousticPacket("ping", self.address, dst))
            self._await_answer(dst, end)
        elif cmd == "V":
            dst = int(command[2:5])
            self._emit(command + b"\r\n")
            self._send(AcousticPacket("voltage_request", self.address, dst))

    def _status_line(self) -> bytes:
        line = b"#A%03dV%05d" % (self.address, self._supply_counts())
        if self.version is not None:
            line += f"R{self.version}B{_BUILD_DATE}".encode()
        return line + b"\r\n"

    def _supply_counts(self) -> int:
        """Supply voltage as the modem's ADC reports it: volts * 65536 / 15."""
        return min(65535, max(0, round(self.supply_v * 65536 / 15)))

    def _send(self, packet: AcousticPacket) -> float:
        end = self._channel.transmit(self, packet)
        self._busy_until_s = end
        return end

    def _await_answer(self, peer: int, tx_end_s: float) -> None:
        self._token += 1
        token = self._token
        self._awaiting = (peer, tx_end_s, token)
        self._channel.schedule(tx_end_s + RESULT_TIMEOUT_S, lambda: self._answer_timed_out(token))

    def _answer_timed_out(self, token: int) -> None:
        if self._awaiting is not None and self._awaiting[2] == token:
            self._awaiting = None
            self._emit(b"#TO\r\n")

    # --- water side -------------------------------------------------------------------------------

    def on_packet(self, packet: AcousticPacket, corrupted_n: int) -> None:
        """A packet heard on the channel (called by AcousticChannel at its arrival time)."""
        self._catch_up()
        if self._silent():
            return
        if packet.kind == "ack":
            self._on_ack(packet)
            return
        if packet.dst is not None and packet.dst != self.address:
            return
        if packet.kind == "broadcast":
            self._last_corrupted_n = corrupted_n
            self._print_received(
                b"#B%03d%02d" % (packet.src, len(packet.payload)), packet.payload, corrupted_n
            )
        elif packet.kind in ("unicast", "unicast_ack"):
            self._last_corrupted_n = corrupted_n
            self._print_received(b"#U%02d" % len(packet.payload), packet.payload, corrupted_n)
            if packet.kind == "unicast_ack":
                self._reply(AcousticPacket("ack", self.address, packet.src))
        elif packet.kind == "ping":
            self._reply(AcousticPacket("ack", self.address, packet.src))
        elif packet.kind == "voltage_request":
            voltage = b"V%05d" % self._supply_counts()
            self._reply(AcousticPacket("broadcast", self.address, None, voltage))

    def _print_received(self, header: bytes, payload: bytes, corrupted_n: int) -> None:
        addendum = b""
        if self.version is not None:
            lqi = max(0, 99 - 10 * corrupted_n)
            addendum = b"Q%02dD+000" % lqi
        self._emit(header + payload + addendum + b"\r\n")

    def _reply(self, packet: AcousticPacket) -> None:
        # Automatic answers go out at once; a modem still transmitting cannot have heard the request
        # (the channel drops it), so the only conflict left is its own pending transmission.
        if self._channel.is_transmitting(self):
            return
        self._send(packet)

    def _on_ack(self, packet: AcousticPacket) -> None:
        if packet.dst != self.address or self._awaiting is None:
            return
        peer, tx_end_s, _ = self._awaiting
        if packet.src != peer:
            return
        self._awaiting = None
        # Time of flight from timing alone, as the firmware measures it: round trip minus the ack's
        # own air time, halved. The true sound speed is the channel's; the firmware's 1500 m/s only
        # enters when the host converts ticks to metres.
        round_trip_s = self._now_s() - tx_end_s - packet_air_time_s("ack", 0)
        ticks = min(99999, max(0, round(round_trip_s / 2 / RANGE_TICK_S)))
        self._emit(b"#R%03dT%05d\r\n" % (peer, ticks))
