"""The robot's end of the acoustic command link: authenticate, de-duplicate, execute, reply.

Frames arrive as unicasts on the Nanomodem. Each is checked (link/frames.py: tag first, then
fields) and classified by the replay guard: NEW frames are executed once and answered; a REPEAT
(the surface retrying after a lost reply: same seq, same bytes) gets the same reply again and is
not executed again; anything forged, replayed or malformed gets no answer at all, so an attacker
cannot even make the robot transmit. The last accepted seq is saved (atomically) BEFORE the command
takes effect, so a reboot cannot reopen a replay. Only authenticated frames count as contact.
"""

from __future__ import annotations

import asyncio
import logging
from collections import deque
from collections.abc import Awaitable, Callable
from dataclasses import dataclass

from zodiaq_fw.drivers.nanomodem import Nanomodem
from zodiaq_fw.errors import AuthError, FrameError, LinkError
from zodiaq_fw.link.auth import ReplayGuard, Verdict
from zodiaq_fw.link.commands import Command, NakReason
from zodiaq_fw.link.frames import Status, UndecodableCommandError, decode_command, encode_reply
from zodiaq_fw.link.keyfile import SequenceStore

log = logging.getLogger(__name__)

# The modem's `$?` is local (serial only, no air time): it is asked this often, which refreshes
# the supply voltage and shows a modem that answers E, says nothing or talks nonsense (s).
HEALTH_POLL_S = 1.0
RETRY_POLL_S = 0.2  # after a failed poll: soon, so a modem back from a fault is seen at once
# The surface sends with an acknowledged unicast: our modem answers it on its own with a 0.105 s
# ack packet, and refuses to transmit (`E`) until that is in the water. Reply after it.
REPLY_DELAY_S = 0.2
# A repeat is answered again (the surface lost our reply), but only this often per frame: an
# attacker replaying the last frame must not turn the robot into a transmitter.
MAX_REPEAT_ANSWERS = 10

Execute = Callable[[Command], NakReason | None]


@dataclass
class LinkStats:
    frames: int = 0  # payloads heard addressed to us
    executed: int = 0  # NEW authenticated frames
    repeats: int = 0  # retries answered again, not executed
    rejected: int = 0  # bad tag, replay, malformed: no answer
    replies_failed: int = 0  # the modem could not send a reply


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
    ) -> None:
        self.modem = modem
        self._key = key
        self._robot = robot_address
        self._surface = surface_address
        self._sequence = sequence
        self._execute = execute
        self._status = status
        self._save = save  # runs the blocking sequence save (the platform's file worker)
        self._guard = ReplayGuard(sequence.load())
        self._repeats_of_last = 0
        self.stats = LinkStats()
        self.executed_frames: deque[bytes] = deque(maxlen=1000)  # newest executed, for diagnosis
        self.last_contact_s: float | None = None  # loop time of the last authenticated frame
        self.supply_v: float | None = None
        self.modem_problem = ""  # why the last health poll failed ("" when the modem answered)

    async def run(self) -> None:
        """Serve frames until cancelled; a bad frame or a modem hiccup never ends the task."""
        await self.modem.open()
        poll = asyncio.create_task(self._poll_health())
        try:
            queue = self.modem.received()
            while True:
                received = await queue.get()
                if received.kind != "unicast":
                    continue  # commands are addressed to us; broadcasts are someone else's
                reply = await self.handle(received.payload, asyncio.get_running_loop().time())
                if reply is not None:
                    await self._send(reply)
        finally:
            poll.cancel()
            await self.modem.close()

    async def handle(self, frame: bytes, now_s: float) -> bytes | None:
        """The reply to send for one payload received at now_s (loop time), or None for silence.

        Frames are handled one at a time: the next is not read before this one is answered.
        """
        self.stats.frames += 1
        try:
            seq, cmd = decode_command(frame, self._key, self._robot)
        except UndecodableCommandError as err:
            # Authentic, but this firmware cannot parse it (e.g. a newer console): NAK, once.
            seq, cmd = err.seq, None
            reason: NakReason | None = err.reason
        except (FrameError, AuthError):
            self.stats.rejected += 1
            return None
        verdict = self._guard.check(seq, frame)
        if verdict is Verdict.REPLAY:
            self.stats.rejected += 1
            return None
        if verdict is Verdict.REPEAT:
            self.stats.repeats += 1
            self._repeats_of_last += 1
            return self._guard.last_reply if self._repeats_of_last <= MAX_REPEAT_ANSWERS else None
        try:
            # fsync on an SD card can take a while: off the loop, before the command acts.
            await self._save(self._sequence.save, seq)
        except AuthError as err:
            # Without a durable seq a reboot would reopen replays: refuse to act, say why in logs.
            log.error("%s", err)
            return None
        self.last_contact_s = now_s  # only a NEW authentic frame proves the operator is there
        if cmd is not None:
            reason = self._execute(cmd)
            self.stats.executed += 1
            self.executed_frames.append(bytes(frame))
        reply = encode_reply(seq, reason is None, reason, self._status(), self._key, self._robot)
        self._guard.accept(seq, frame, reply)
        self._repeats_of_last = 0
        return reply

    async def _send(self, reply: bytes) -> None:
        await asyncio.sleep(REPLY_DELAY_S)
        try:
            await self.modem.unicast(self._surface, reply)
        except LinkError as err:
            self.stats.replies_failed += 1
            log.warning("reply not sent: %s", err)

    @property
    def problem(self) -> str:
        """Why the modem is not usable now ("" when its port is open and it answers polls)."""
        return self.modem_problem or ("" if self.modem.up else "serial port lost")

    async def _poll_health(self) -> None:
        while True:
            try:
                self.supply_v = (await self.modem.status()).supply_v
            except LinkError as err:
                self.modem_problem = str(err)
            else:
                self.modem_problem = ""
            await asyncio.sleep(RETRY_POLL_S if self.modem_problem else HEALTH_POLL_S)
