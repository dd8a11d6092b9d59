"""The robot's end of the acoustic command link: authenticate, de-duplicate, execute, reply.

Frames arrive as unicasts on the Nanomodem, and the emergency SURFACE as a broadcast (its own tag
domain, link/auth.py). Each is checked (link/frames.py: tag first, then fields) and classified by
the replay guard on its seq = command number | attempt number:
- NEW (a number above the last): the seq is saved (atomically) BEFORE the command takes effect, so
  a reboot cannot execute it again; executed once; answered ACK or NAK.
- RETRY (a fresh attempt at the last number: the surface lost our reply): not executed, not saved
  (after a reboot the number's attempts are STALE, which is safe); answered with the original
  verdict, the current status and history, echoing the retry's seq.
- STALE (an older number or attempt: replays, duplicates), forged or malformed: no answer at all.
Every reply carries the history of the 8 numbers before its own (frames.History), so the surface
learns what ran even when replies were lost. Only NEW and RETRY frames count as contact.

Bound on transmissions: the robot answers each distinct authentic seq at most once (a pair heard
whole: its one reply twice, for its two frames), and a held reply replaced by a newer one is never
sent, so its replies never outnumber the authentic frames it heard, nor the operator's own
transmissions. Replaying any frame the robot has heard, any number of times, makes it transmit
nothing (a replayed frame it never heard draws the one answer the original would have). The
robot's Nanomodem still acknowledges, by itself, every acknowledged unicast (`$M`) addressed to it
(a 0.105 s packet) before the firmware sees it; no firmware can stop that. The simulated
attacker sends `$U`, which draws nothing.

Pairs: the surface sends an attempt either as one acknowledged frame on an odd attempt number, or
(urgent commands, and any command on a lossy link) as a pair: an unacknowledged copy on the even
number, then at once the acknowledged copy on the next, odd one. Answering the even copy at once
would collide with the odd one (half duplex), so its command runs at once but its reply is held
for pair_wait_s; if the odd copy arrives meanwhile, its reply (echoing the odd seq) replaces the
held one and goes out twice, back to back: pairs are sent when replies are being lost, and two
copies halve the chance that the surface hears none (at 25 % loss and 2 % corrupted bytes, from
about 0.5 to 0.25), which spares it a retry cycle of several seconds. Odd copies are answered
REPLY_DELAY_S after arrival. One transmitter sends replies one at a time; a newer frame's reply
replaces one not yet sent, and a second copy gives way to it.
"""

from __future__ import annotations

import asyncio
import dataclasses
import logging
from collections import deque
from collections.abc import Awaitable, Callable
from dataclasses import dataclass

from zodiaq_fw.drivers.nanomodem import Nanomodem
from zodiaq_fw.drivers.nanomodem_protocol import PING_AIR_TIME_S, air_time_s
from zodiaq_fw.errors import AuthError, FrameError, LinkError
from zodiaq_fw.link.auth import ReplayGuard, Verdict
from zodiaq_fw.link.commands import Command, NakReason, ReportCommand
from zodiaq_fw.link.frames import (
    BROADCAST,
    MIN_COMMAND_LEN,
    Report,
    Status,
    UndecodableCommandError,
    completes_pair,
    decode_command,
    encode_reply,
    split_seq,
)
from zodiaq_fw.link.keyfile import SequenceStore

log = logging.getLogger(__name__)

# The modem's `$?` is local (serial only, no air time): it is asked this often, which refreshes
# the supply voltage and shows a modem that answers E, says nothing or talks nonsense (s).
HEALTH_POLL_S = 1.0
RETRY_POLL_S = 0.2  # after a failed poll: soon, so a modem back from a fault is seen at once
# The surface sends with an acknowledged unicast: our modem answers it on its own with a 0.105 s
# ack packet, and refuses to transmit (`E`) until that is in the water. Reply after it.
REPLY_DELAY_S = 0.2
PAIR_MARGIN_S = 0.1  # serial and scheduling slack between the two copies of a pair


def pair_wait_s(frame_n: int) -> float:
    """How long the reply to the even copy of an n-byte command is held, s.

    Long enough for the odd copy to arrive and be acknowledged by our modem, then the usual delay.
    """
    return REPLY_DELAY_S + air_time_s(frame_n) + PING_AIR_TIME_S + PAIR_MARGIN_S


PAIR_WAIT_S = pair_wait_s(MIN_COMMAND_LEN)  # 0.81 s for the 8-byte commands (the urgent ones)

Execute = Callable[[Command], NakReason | None]


@dataclass
class LinkStats:
    frames: int = 0  # payloads heard (unicasts to us and broadcasts)
    executed: int = 0  # NEW frames handed to the daemon (ACK or NAK)
    retries: int = 0  # RETRY frames answered, not executed
    stale: int = 0  # authentic but old (replays, duplicates): no answer
    rejected: int = 0  # bad tag, malformed, other version: no answer
    replies_sent: int = 0
    replies_failed: int = 0  # the modem could not send a reply
    answered_airtime_s: float = 0.0  # air time of the replies sent


@dataclass(frozen=True)
class ScheduledReply:
    """A reply and when to transmit it (loop time)."""

    frame: bytes
    seq: int  # the seq it echoes
    send_at_s: float
    copies: int = 1  # 2 for a pair heard whole (module docstring)


class CommandLink:
    """Runs as one daemon task per modem."""

    def __init__(
        self,
        modem: Nanomodem,
        key: bytes,
        robot_address: int,
        surface_address: int,
        sequence: SequenceStore,
        execute: Execute,
        status: Callable[[], Status],
        save: Callable[[Callable[[int], None], int], Awaitable[None]],
        report: Callable[[], Report] = Report,
    ) -> None:
        self.modem = modem
        self._key = key
        self._robot = robot_address
        self._surface = surface_address
        self._sequence = sequence
        self._execute = execute
        self._status = status
        self._report = report  # what a reply to REPORT adds
        self._save = save  # runs the blocking sequence save (the platform's file worker)
        self._guard = ReplayGuard(sequence.load())
        self.stats = LinkStats()
        self.executed_frames: deque[bytes] = deque(maxlen=1000)  # newest executed, for diagnosis
        # (number, seq, loop time s) of each executed command, newest last, for diagnosis
        self.executed_log: deque[tuple[int, int, float]] = deque(maxlen=1000)
        self.last_contact_s: float | None = None  # loop time of the last NEW or RETRY frame
        self.supply_v: float | None = None
        self.modem_problem = ""  # why the last health poll failed ("" when the modem answered)
        self._timer: asyncio.TimerHandle | None = None  # the held reply's send time
        self._held: ScheduledReply | None = None  # the reply the timer holds
        self._due: ScheduledReply | None = None  # a reply whose time has come
        self._due_event = asyncio.Event()

    async def run(self) -> None:
        """Serve frames until cancelled; a bad frame or a modem hiccup never ends the task."""
        await self.modem.open()
        loop = asyncio.get_running_loop()
        tasks = [asyncio.create_task(self._poll_health()), asyncio.create_task(self._transmit())]
        try:
            queue = self.modem.received()
            while True:
                received = await queue.get()
                scheduled = await self.handle(
                    received.payload, loop.time(), broadcast=received.kind == "broadcast"
                )
                if scheduled is not None:
                    self._schedule(scheduled)
        finally:
            if self._timer is not None:
                self._timer.cancel()
            for task in tasks:
                task.cancel()
            await self.modem.close()

    async def handle(
        self, frame: bytes, now_s: float, *, broadcast: bool = False
    ) -> ScheduledReply | None:
        """The reply to one payload received at now_s (loop time), or None for silence.

        broadcast: the payload came as a Nanomodem broadcast (the emergency SURFACE's domain).
        """
        self.stats.frames += 1
        reason: NakReason | None = None
        try:
            seq, cmd = decode_command(frame, self._key, BROADCAST if broadcast else self._robot)
        except UndecodableCommandError as err:
            # Authentic, but this firmware cannot parse it (e.g. a newer console): NAK, once.
            seq, cmd, reason = err.seq, None, err.reason
        except (FrameError, AuthError):
            self.stats.rejected += 1
            return None
        verdict = self._guard.check(seq)
        if verdict is Verdict.STALE:
            self.stats.stale += 1
            return None
        number, attempt = split_seq(seq)
        if verdict is Verdict.NEW:
            try:
                # fsync on an SD card can take a while: off the loop, before the command acts.
                await self._save(self._sequence.save, seq)
            except AuthError as err:
                # Without a durable seq a reboot would reopen replays: refuse to act, say why.
                log.error("%s", err)
                return None
            if cmd is not None:
                reason = self._execute(cmd)
                self.stats.executed += 1
                self.executed_frames.append(bytes(frame))
                self.executed_log.append((number, seq, now_s))
            self._guard.accept_new(seq, reason)
        else:
            reason = self._guard.accept_retry(seq)
            self.stats.retries += 1
        self.last_contact_s = now_s  # a fresh authentic seq: the operator is there
        reply = encode_reply(
            seq,
            reason is None,
            reason,
            self._status(),
            self._key,
            self._robot,
            self._guard.history(number),
            self._report() if isinstance(cmd, ReportCommand) else None,
        )
        delay_s = pair_wait_s(len(frame)) if attempt % 2 == 0 else REPLY_DELAY_S
        return ScheduledReply(reply, seq, now_s + delay_s)

    def _schedule(self, scheduled: ScheduledReply) -> None:
        """Make scheduled the next reply; it replaces any reply not yet handed to the modem.

        The odd copy of a pair whose even copy's reply is still held: both copies were heard,
        and the one reply goes out twice (two frames heard, two sent).
        """
        held = self._held
        if self._timer is not None:
            self._timer.cancel()
        self._due = self._held = None
        if held is not None and completes_pair(held.seq, scheduled.seq):
            scheduled = dataclasses.replace(scheduled, copies=2)
        loop = asyncio.get_running_loop()
        self._held = scheduled
        self._timer = loop.call_at(scheduled.send_at_s, self._fall_due, scheduled)

    def _fall_due(self, scheduled: ScheduledReply) -> None:
        self._timer = self._held = None
        self._due = scheduled
        self._due_event.set()

    async def _transmit(self) -> None:
        """The one transmitter: replies go out one at a time, never overlapping."""
        while True:
            await self._due_event.wait()
            self._due_event.clear()
            scheduled, self._due = self._due, None
            for copy in range(scheduled.copies if scheduled is not None else 0):
                if copy and (self._due is not None or self._held is not None):
                    break  # a newer frame came meanwhile: its reply, not this one's copy
                await self._send(scheduled.frame)

    async def _send(self, reply: bytes) -> None:
        try:
            await self.modem.unicast(self._surface, reply)
        except LinkError as err:
            self.stats.replies_failed += 1
            log.warning("reply not sent: %s", err)
        else:
            self.stats.replies_sent += 1
            self.stats.answered_airtime_s += air_time_s(len(reply))

    @property
    def problem(self) -> str:
        """Why the modem is not usable now ("" when its port is open and it answers polls)."""
        return self.modem_problem or ("" if self.modem.up else "serial port lost")

    async def _poll_health(self) -> None:
        while True:
            try:
                own = await self.modem.status()
            except LinkError as err:
                self.modem_problem = str(err)
            else:
                self.supply_v = own.supply_v
                # A swapped or re-configured modem answers $? but hears no unicast for us.
                self.modem_problem = (
                    ""
                    if own.address == self._robot
                    else f"modem address {own.address:03d}, want {self._robot:03d}"
                )
            await asyncio.sleep(RETRY_POLL_S if self.modem_problem else HEALTH_POLL_S)
