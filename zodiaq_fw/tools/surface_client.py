"""The surface station's client: the delivery policy (link/delivery.py) on a real Nanomodem.

Two tasks while `run()` runs: a reader that takes every authentic reply to the dispatcher, and a
sender that transmits the dispatcher's next order, one attempt at a time:
- an attempt is one acknowledged unicast (`$M`, odd attempt number); the modem's
  acknowledgement gives the range (hardware.md section 7), then the robot's reply is awaited for
  the measured round trip (delivery.RetryTimer);
- urgent commands, retries, and every attempt while the link is losing replies go as a pair: an
  unacknowledged copy (`$U`, the even number) at once followed by the acknowledged one, so one
  lost packet does not cost the command a 4 s modem timeout; the robot holds its reply to the
  even copy until the odd one has passed, and answers a pair it heard whole twice
  (command_link.py): after the first copy heard, the console leaves the water to the second;
- a surface command whose unicasts keep going unacknowledged also goes out once as an emergency
  broadcast (`$B`, frames.BROADCAST), which every robot holding the key obeys.
Sequence numbers are saved before the first transmission of each number, so a console restarted
after a crash never reuses one.
"""

from __future__ import annotations

import asyncio
import logging
import random
from collections.abc import Callable
from dataclasses import dataclass

from zodiaq_fw.control.helm import MISSION_MODE_CODE, MODE_CODES
from zodiaq_fw.control.safety import FailsafeKind
from zodiaq_fw.drivers.nanomodem import Nanomodem
from zodiaq_fw.drivers.nanomodem_protocol import ADDRESS_MAX, Received, air_time_s
from zodiaq_fw.errors import LinkError
from zodiaq_fw.link import frames, registry
from zodiaq_fw.link.auth import KEY_LEN
from zodiaq_fw.link.commands import Command, ReportCommand, StatusCommand, SurfaceCommand
from zodiaq_fw.link.delivery import ATTEMPTS_PER_NUMBER, Dispatcher, Order, Outcome, RetryTimer
from zodiaq_fw.link.keyfile import SequenceStore

_log = logging.getLogger(__name__)

DEFAULT_RETRIES = ATTEMPTS_PER_NUMBER - 1  # 15: every attempt a command number holds
RANGE_WARN_FRACTION = 0.8  # warn when the robot is this far out of the configured range
BROADCAST_AFTER_UNACKED = 2  # surface goes out as a broadcast after this many unacked attempts
# Attempts go as pairs of copies (one lost packet then costs no 4 s modem timeout) once the
# fraction of attempts without a reply, averaged with this gain, is above PAIR_ABOVE_LOSS.
LOSS_GAIN = 0.2
# A reply arrives about 0.8 s after the modem's ack (0.2 s at the robot, 0.54 s of air time):
# how long the channel is left to it when a more urgent command is waiting, s.
REPLY_DUE_S = 1.0
PAIR_ABOVE_LOSS = 0.15
# The robot answers a pair it heard whole with two copies of its reply, back to back: from the
# end of the first to the end of the second, the second's air time and this (the robot's transmit
# guard, both serial lines, slack), s.
SECOND_COPY_GAP_S = 0.3


def _second_copy_s(reply_n: int) -> float:
    """How long after the first copy of an n-byte reply the second has arrived, s."""
    return air_time_s(reply_n) + SECOND_COPY_GAP_S


def _reply_len(cmd: Command) -> int:
    """Bytes of the robot's reply to cmd."""
    return frames.REPORT_REPLY_LEN if isinstance(cmd, ReportCommand) else frames.REPLY_LEN


def _extra_s(reply_len: int) -> float:
    """How much longer than the usual reply one of reply_len bytes is on the water, s (a reply
    to REPORT carries the report; the round trips the retry timer learns are the short ones)."""
    return air_time_s(reply_len) - air_time_s(frames.REPLY_LEN)


MODE_NAMES = {code: mode.value for mode, code in MODE_CODES.items()} | {
    MISSION_MODE_CODE: "MISSION"
}
"""The daemon's mode numbers as sent in every reply's status."""


@dataclass
class ClientStats:
    """Counters over a client's life."""

    submitted: int = 0
    transmissions: int = 0
    retries: int = 0  # attempts after an order's first
    broadcasts: int = 0
    replies: int = 0  # authentic replies heard


class SurfaceClient:
    """Delivers operator commands to one robot; see the module docstring."""

    def __init__(
        self,
        modem: Nanomodem,
        robot_address: int,
        key: bytes,
        seq_store: SequenceStore,
        retries: int = DEFAULT_RETRIES,
        rng: random.Random | None = None,
        acoustic_range_m: float | None = None,
        on_update: Callable[[Order], None] | None = None,
    ) -> None:
        if not 0 <= robot_address <= ADDRESS_MAX:
            raise ValueError(f"robot address {robot_address} outside 0..{ADDRESS_MAX}")
        if len(key) != KEY_LEN:
            raise ValueError(f"link key is {len(key)} bytes, want {KEY_LEN}")
        if not 0 <= retries < ATTEMPTS_PER_NUMBER:
            raise ValueError(f"retries {retries} outside 0..{ATTEMPTS_PER_NUMBER - 1}")
        self._modem = modem
        self._robot = robot_address
        self._key = key
        self._seq_store = seq_store
        self._rng = rng if rng is not None else random.Random()
        self.acoustic_range_m = acoustic_range_m
        self.on_update = on_update
        self.dispatcher = Dispatcher(retries + 1)
        self.timer = RetryTimer()
        self.stats = ClientStats()
        self.sent_frames: list[bytes] = []  # every frame this client put in the water
        self._changed = asyncio.Event()  # a reply, a submission or an ending: look again
        self._acked: tuple[int, float] | None = None  # (seq, time) of the latest modem ack
        # After an acknowledged frame the robot's reply is on its way: transmitting before it
        # has arrived would deafen both ends (half duplex), so the next frame waits for it.
        self._quiet_until_s = 0.0
        self._copy_sent: int | None = None  # the seq of the latest unacknowledged copy sent
        self._pair_seq: int | None = None  # the odd seq of the latest pair sent whole
        self._last_reply_seq: int | None = None
        self._settle_poll: Order | None = None  # the latest status poll made to settle UNKNOWNs
        self._poll_failed = False  # it got no reply: no more until the robot is heard again
        self._loss = 0.0  # running fraction of attempts that got no reply

    @property
    def modem(self) -> Nanomodem:
        return self._modem

    @property
    def robot_address(self) -> int:
        return self._robot

    # --- operator side ----------------------------------------------------------------------------

    def submit(self, cmd: Command, *, broadcast: bool = False, internal: bool = False) -> Order:
        """Queue cmd (ValueError if it cannot be framed); `run()` delivers it."""
        cmd.encode_args()  # refuse now what no frame can carry
        entry = registry.entry_for(cmd, broadcast=broadcast)
        order, ended = self.dispatcher.submit(
            cmd,
            self._now(),
            urgent=entry.urgent,
            group=entry.group,
            supersedes=entry.supersedes,
            broadcast=entry.broadcast,
            internal=internal,
        )
        self.stats.submitted += 1
        if not internal:
            self._poll_failed = False
        for old in ended:
            self._notify(old)
        self._changed.set()
        return order

    async def send(self, cmd: Command, *, broadcast: bool = False) -> Order:
        """Queue cmd and wait until it has ended (for one-shot use; `run()` must be running)."""
        order = self.submit(cmd, broadcast=broadcast)
        await self.until(lambda: not order.outcome.live)
        return order

    async def until(self, done: Callable[[], bool]) -> None:
        while not done():
            self._changed.clear()
            await self._changed.wait()

    def idle(self) -> bool:
        """Nothing left to send or settle."""
        return not self.dispatcher.live()

    # --- tasks ------------------------------------------------------------------------------------

    async def run(self) -> None:
        """Deliver orders until cancelled."""
        reader = asyncio.create_task(self._read_replies())
        try:
            while True:
                order = self.dispatcher.next_order()
                if order is None:
                    if self.dispatcher.unsettled() and not self._poll_failed:
                        # An UNKNOWN waits for a reply's history: ask for one (once, until the
                        # robot is heard again or the operator sends something).
                        poll = self.submit(StatusCommand(), internal=True)
                        self._settle_poll = poll
                        continue
                    self._changed.clear()
                    await self._changed.wait()
                    continue
                await self._attempt(order)
                if order is self._settle_poll and order.outcome is Outcome.UNKNOWN:
                    self._poll_failed = True
        finally:
            reader.cancel()

    async def _read_replies(self) -> None:
        received = self._modem.received()
        while True:
            packet = await received.get()
            reply = self._decode(packet)
            if reply is None:
                continue
            self.stats.replies += 1
            self._poll_failed = False
            now = self._now()
            self._quiet_until_s = 0.0
            if reply.seq == self._pair_seq:
                # The robot answers a pair it heard whole twice: leave the water to the second
                # copy (its air time after this one; wasted if the first was lost and this is it).
                self._pair_seq = None
                self._quiet_until_s = now + _second_copy_s(len(packet.payload))
            elif reply.seq == self._last_reply_seq:
                continue  # the second copy of a reply already taken in
            self._last_reply_seq = reply.seq
            if self._acked is not None and self._acked[0] == reply.seq:
                # unambiguous: each seq is sent once
                reply_len = frames.REPLY_LEN if reply.report is None else frames.REPORT_REPLY_LEN
                extra_s = _extra_s(reply_len)
                self.timer.sample(now - self._acked[1] - extra_s)
                self._acked = None
            for order in self.dispatcher.on_reply(reply, now):
                self._notify(order)
            self._changed.set()

    async def _attempt(self, order: Order) -> None:
        d = self.dispatcher
        quiet_s = self._quiet_until_s - self._now()
        if quiet_s > 0.0:
            await asyncio.sleep(quiet_s)
            if d.next_order() is not order:
                return  # superseded or overtaken meanwhile: choose again
        if d.needs_number(order):
            d.begin(order, self._new_number())
        d.start_attempt(order)
        if order.attempts > 1:
            self.stats.retries += 1
        if order.broadcast:
            await self._transmit_broadcast(order)
            if not await self._await_reply(order, self.timer.timeout_s):
                d.give_up(order, self._now())  # one frame: UNKNOWN unless a robot answered
                self._notify(order)
            return
        paired = self._paired(order)
        if paired:
            await self._transmit(order, acknowledged=False)
            if not order.outcome.live:
                return  # superseded while its copy was on the water: nothing more to send
        try:
            range_m = await self._transmit(order, acknowledged=True)
        except LinkError as err:
            _log.warning("#%d: attempt %d failed: %s", order.ticket, order.attempts, err)
            range_m, wait_s = None, self.timer.timeout_s  # it may have gone out
        else:
            # No modem ack: #TO came 4 s after the packet, so a reply would be in by now.
            wait_s = 0.0 if range_m is None else self.timer.timeout_s
        if wait_s:
            wait_s += _extra_s(_reply_len(order.command))
            if paired:  # a pair heard whole is answered twice: the second copy comes this late
                wait_s += _second_copy_s(_reply_len(order.command))
        got = await self._await_reply(order, wait_s)
        self._loss = (1.0 - LOSS_GAIN) * self._loss + LOSS_GAIN * (0.0 if got else 1.0)
        if got or not order.outcome.live:
            return
        order.unacked = 0 if range_m is not None else order.unacked + 1
        if d.attempt_failed(order, self._now()):
            self._notify(order)
            return
        if (
            isinstance(order.command, SurfaceCommand)
            and order.unacked >= BROADCAST_AFTER_UNACKED
            and not order.broadcast_sent
        ):
            order.broadcast_sent = True
            await self._transmit_broadcast(order)
            if await self._await_reply(order, self.timer.timeout_s):
                return
        # The random pause before the retry; a more urgent order cuts it short (and sets it aside).
        await self._await_reply(order, self.timer.pause_s(order.fails, self._rng))

    def _paired(self, order: Order) -> bool:
        """Whether this attempt goes as a pair of copies: urgent, retried, or a lossy link."""
        return order.urgent or order.fails > 0 or self._loss > PAIR_ABOVE_LOSS

    async def _transmit(self, order: Order, *, acknowledged: bool) -> float | None:
        """Put one frame of order in the water; the range if the modem acknowledged it.

        Raises LinkError when the modem refused or did not answer an acknowledged unicast.
        """
        seq = self.dispatcher.take_attempt(order, copy=not acknowledged)
        frame = frames.encode_command(order.command, seq, self._key, self._robot)
        self.sent_frames.append(frame)
        self.stats.transmissions += 1
        if not acknowledged:
            try:
                await self._modem.unicast(self._robot, frame)
            except LinkError as err:
                _log.warning("#%d seq %d: copy not sent: %s", order.ticket, seq, err)
            else:
                self._copy_sent = seq
            return None
        paired = self._copy_sent is not None and frames.completes_pair(self._copy_sent, seq)
        self._pair_seq = seq if paired else None
        range_m = await self._modem.unicast_ack(self._robot, frame)  # LinkError to the caller
        if range_m is not None:
            self._acked = (seq, self._now())
            reply_s = min(self.timer.timeout_s, REPLY_DUE_S) + _extra_s(_reply_len(order.command))
            self._quiet_until_s = self._now() + reply_s
            order.range_m = range_m
        return range_m

    async def _transmit_broadcast(self, order: Order) -> None:
        seq = self.dispatcher.take_attempt(order)
        frame = frames.encode_command(SurfaceCommand(), seq, self._key, frames.BROADCAST)
        self.sent_frames.append(frame)
        self.stats.transmissions += 1
        self.stats.broadcasts += 1
        try:
            await self._modem.broadcast(frame)
        except LinkError as err:
            _log.warning("#%d seq %d: emergency broadcast not sent: %s", order.ticket, seq, err)

    async def _await_reply(self, order: Order, timeout_s: float) -> bool:
        """Wait up to timeout_s for order to end or to be preempted; True if it ended."""
        deadline = self._now() + timeout_s
        while order.outcome.live and not self.dispatcher.preempted(order):
            remaining = deadline - self._now()
            if remaining <= 0.0:
                break
            self._changed.clear()
            try:
                # asyncio.timeout, not wait_for: in 3.11 wait_for can swallow a cancellation
                # that arrives as the event is set, and the client would never stop.
                async with asyncio.timeout(remaining):
                    await self._changed.wait()
            except TimeoutError:
                break
        if order.outcome.live and self.dispatcher.preempted(order):
            self.dispatcher.set_aside(order)
        return not order.outcome.live

    def _new_number(self) -> int:
        number = frames.split_seq(self._seq_store.load())[0] + 1
        # Saved before the first transmission, with its last attempt number: after a crash the
        # next number is fresh, never one the robot may already have executed.
        self._seq_store.save(frames.make_seq(number, frames.MAX_ATTEMPTS - 1))
        return number

    def _decode(self, packet: Received) -> frames.Reply | None:
        try:
            return frames.decode_reply(packet.payload, self._key, self._robot)
        except LinkError as err:  # FrameError or AuthError: noise, another link, a forgery
            _log.debug("ignored %s packet of %d bytes: %s", packet.kind, len(packet.payload), err)
            return None

    def _notify(self, order: Order) -> None:
        if self.on_update is not None and not order.internal:
            self.on_update(order)

    def _now(self) -> float:
        return asyncio.get_running_loop().time()

    def range_warning(self, range_m: float | None) -> str | None:
        """A warning when range_m nears the configured acoustic range, else None."""
        limit = self.acoustic_range_m
        if range_m is None or limit is None or range_m < RANGE_WARN_FRACTION * limit:
            return None
        return f"robot at {range_m:.1f} m of the {limit:g} m acoustic range"


def order_line(order: Order, warning: str | None = None) -> str:
    """One line per ended order, e.g. "#3 depth 1.5 m: executed (ACK) | <status> | range ..."."""
    head = f"#{order.ticket} {registry.describe_command(order.command)}"
    if order.broadcast:
        head += " (broadcast)"
    word = order.outcome.value
    if order.outcome is Outcome.REFUSED and order.reason is not None:
        word += f" (NAK {order.reason.name})"
    elif order.outcome is Outcome.SUPERSEDED and order.executed is not None:
        word += " (the robot had executed it)" if order.executed else " (never executed)"
    elif order.settled_by is not None:
        word += " (told by a later reply)"
    parts = [f"{head}: {word}"]
    if order.reply is not None:
        parts.append(format_status(order.reply.status))
        if order.reply.report is not None:
            parts.append(format_report(order.reply.report))
    parts.append("range " + ("unknown" if order.range_m is None else f"{order.range_m:.1f} m"))
    if warning:
        parts.append(f"WARNING {warning}")
    elapsed = "" if order.ended_s is None else f", {order.ended_s - order.submitted_s:.1f} s"
    n = order.attempts
    parts.append(f"{n} attempt{'' if n == 1 else 's'}{elapsed}")
    return " | ".join(parts)


def queue_lines(dispatcher: Dispatcher) -> list[str]:
    """The live orders in sending order, one line each."""
    live = sorted(dispatcher.live(), key=lambda o: (o.priority, o.ticket))
    if not live:
        return ["queue empty"]
    lines = []
    for i, o in enumerate(live):
        state = "waiting to be settled" if o.awaiting_settlement else o.outcome.value
        tries = f", {o.attempts} attempt{'' if o.attempts == 1 else 's'}" if o.attempts else ""
        mark = ">" if i == 0 else " "
        urgent = " urgent" if o.urgent else ""
        lines.append(
            f"{mark} #{o.ticket} {registry.describe_command(o.command)}{urgent}: {state}{tries}"
        )
    return lines


def _or_unknown(value: float | None, fmt: str, unit: str) -> str:
    return "unknown" if value is None else f"{value:{fmt}} {unit}"


def format_status(status: frames.Status) -> str:
    """A reply's status on one line: depth, heading, mode, failsafes, supply, camera."""
    mode = MODE_NAMES.get(status.mode, str(status.mode))
    # Rounded before wrapping, so 359.99 deg reads 0.0 deg as on a compass, not 360.0.
    heading_deg = None if status.heading_deg is None else round(status.heading_deg, 1) % 360.0
    failsafes = ",".join(k.label for k in FailsafeKind if status.failsafes >> k & 1) or "none"
    unknown = status.failsafes & ~sum(1 << k for k in FailsafeKind)
    if unknown:
        failsafes += f",{unknown:#06x}"
    return (
        f"depth {_or_unknown(status.depth_m, '.2f', 'm')} "
        f"heading {_or_unknown(heading_deg, '.1f', 'deg')} mode {mode} "
        f"failsafes {failsafes} supply {_or_unknown(status.supply_v, '.1f', 'V')}"
        + (" camera recording" if status.recording else "")
        + (" camera fault" if status.camera_fault else "")
    )


def format_report(report: frames.Report) -> str:
    """A reply's report on one line: failed motors, the self-test's findings, shares, suspect."""
    failed = " ".join(f"M{m}" for m in sorted(report.failed_motors)) or "none"
    found = [
        f"M{m} {v.name.lower()}" + (f" {gain:.2f}" if v is frames.MotorVerdict.WEAK else "")
        for m, (v, gain) in enumerate(report.motors, start=1)
        if v is not frames.MotorVerdict.OK
    ]
    if all(v is frames.MotorVerdict.UNTESTED for v, _ in report.motors):
        selftest = "not run"
    else:
        selftest = ", ".join([*found, "the rest ok"]) if found else "all ok"
    shares = " ".join(
        f"{name} {'unknown' if share is None else f'{100 * share:.0f} %'}"
        for name, share in zip(("depth", "heading", "planar"), report.shares)
    )
    suspect = f"M{report.suspect}" if report.suspect else "none"
    return f"failed {failed} selftest {selftest} shares {shares} suspect {suspect}"
