"""The surface console against the robot's CommandLink on simulated modems: replies, retries,
forgeries, the queue, the emergency broadcast.

Both modems are SimNanomodems on one AcousticChannel, driven in-process by the Nanomodem driver
in virtual time (hw_sim.vtime), so lossy runs of minutes take milliseconds. One test runs the whole
`zodiaq-fw surface` command over a real pty in real time, as on a surface station.
"""

from __future__ import annotations

import asyncio
import io
import random
import re
import threading
from collections.abc import AsyncIterator, Awaitable, Callable, Iterator
from contextlib import asynccontextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TypeVar

import numpy as np
import pytest

from hw_sim.acoustic import AcousticChannel
from hw_sim.modem import SimNanomodem
from hw_sim.pty_bridge import open_pty_modem
from hw_sim.vtime import VirtualTimeLoop
from zodiaq_fw.command_link import CommandLink
from zodiaq_fw.drivers.nanomodem import Nanomodem
from zodiaq_fw.drivers.nanomodem_protocol import Received
from zodiaq_fw.hal import InlineBusWorker
from zodiaq_fw.link import frames
from zodiaq_fw.link.commands import (
    AccelCommand,
    Command,
    CommandLimits,
    DepthCommand,
    HoldCommand,
    NakReason,
    ReportCommand,
    RotateCommand,
    StatusCommand,
    StopCommand,
    SurfaceCommand,
    validate,
)
from zodiaq_fw.link.delivery import INITIAL_TIMEOUT_S, Order, Outcome, RetryTimer
from zodiaq_fw.link.keyfile import SequenceStore
from zodiaq_fw.tools.surface import surface_main
from zodiaq_fw.tools.surface_client import SurfaceClient, order_line

T = TypeVar("T")
KEY = bytes(range(32))
WRONG_KEY = bytes(range(1, 33))
ROBOT = 7
SURFACE = 0
ROBOT_AT = np.array([10.0, 10.0, -2.0])
SURFACE_AT = np.array([0.0, 0.0, -0.5])
DISTANCE_M = float(np.linalg.norm(ROBOT_AT - SURFACE_AT))  # 14.22 m
RANGE_TOL_M = 0.05  # the modem reports ranges in 31.25 us * 1500 m/s = 0.047 m steps
LIMITS = CommandLimits(max_depth_m=10.0, cap=0.8, max_accel_mps2=0.5)
ROBOT_STATUS = frames.Status(depth_m=1.02, heading_deg=90.0, mode=1, failsafes=0, supply_v=12.1)
REPLY_DELAY_S = 0.2
"""The fake robot's processing time; also lets its modem finish the automatic 0.105 s ack."""
BYTE_S = 10 / 9600
"""One byte on a modem's serial line (8N1 at 9600 Bd), both ways: 1.0417 ms."""


def run(main: Callable[[], Awaitable[T]]) -> T:
    loop = VirtualTimeLoop()
    try:
        return loop.run_until_complete(asyncio.wait_for(main(), timeout=3600.0))
    finally:
        loop.close()


class RobotModem:
    """The robot's Nanomodem as CommandLink sees it, with a tap on its replies.

    mute: hear and execute, never reply; forge_first: a wrong-key ACK before each genuine reply.
    """

    def __init__(self, modem: Nanomodem, *, mute: bool = False, forge_first: bool = False) -> None:
        self._modem = modem
        self.mute = mute
        self.forge_first = forge_first
        self.replies: list[bytes] = []

    def __getattr__(self, name: str) -> object:
        return getattr(self._modem, name)

    async def unicast(self, addr: int, payload: bytes) -> None:
        if self.forge_first:
            genuine = frames.decode_reply(payload, KEY, ROBOT)
            forged_status = replace(ROBOT_STATUS, depth_m=9.99)
            forged = frames.encode_reply(genuine.seq, True, None, forged_status, WRONG_KEY, ROBOT)
            await self._modem.unicast(addr, forged)
        if not self.mute:
            self.replies.append(bytes(payload))
            await self._modem.unicast(addr, payload)


@dataclass
class Robot:
    """The robot's end: the firmware's CommandLink with an execute that records and validates."""

    link: CommandLink
    modem: RobotModem
    executed: list[Command] = field(default_factory=list)
    stored_at_arrival: list[int] = field(default_factory=list)  # surface store at each execute

    @property
    def executed_seqs(self) -> list[int]:
        return [seq for _, seq, _ in self.link.executed_log]


def make_robot(modem: Nanomodem, folder: Path, surface_store: SequenceStore, **tap: bool) -> Robot:
    tapped = RobotModem(modem, **tap)
    robot: Robot

    def execute(cmd: Command) -> NakReason | None:
        robot.executed.append(cmd)
        robot.stored_at_arrival.append(surface_store.load())
        return validate(cmd, LIMITS)

    link = CommandLink(
        tapped,  # type: ignore[arg-type]  # a tap on the real driver
        KEY,
        ROBOT,
        SURFACE,
        SequenceStore(folder / "robot.seq"),
        execute,
        lambda: ROBOT_STATUS,
        InlineBusWorker().call,
    )
    robot = Robot(link, tapped)
    return robot


@dataclass
class Pool:
    loop: asyncio.AbstractEventLoop
    channel: AcousticChannel
    surface: Nanomodem
    robot: Robot | None
    store: SequenceStore


@asynccontextmanager
async def pool_of(
    tmp_path: Path,
    *,
    loss: float = 0.0,
    seed: int = 5,
    robot: bool = True,
    robot_modem_address: int = ROBOT,
    **fake: bool,
) -> AsyncIterator[Pool]:
    """Surface modem 0 and (unless robot=False) the robot (CommandLink) at modem 7, 14.2 m apart."""
    loop = asyncio.get_running_loop()
    channel = AcousticChannel(np.random.default_rng(seed), loop.call_at, loop.time, loss=loss)
    surface_sim = SimNanomodem(SURFACE, channel, lambda: SURFACE_AT, loop.time)
    surface = Nanomodem(surface_sim)
    store = SequenceStore(tmp_path / "surface-7.seq")
    robot_modem = None
    robot_side = None
    tasks = []
    if robot:
        robot_sim = SimNanomodem(robot_modem_address, channel, lambda: ROBOT_AT, loop.time)
        robot_modem = Nanomodem(robot_sim)
        robot_side = make_robot(robot_modem, tmp_path, store, **fake)
        tasks.append(asyncio.create_task(robot_side.link.run()))
    await surface.open()
    try:
        yield Pool(loop, channel, surface, robot_side, store)
    finally:
        for task in tasks:
            task.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        await surface.close()


@asynccontextmanager
async def client_of(pool: Pool, **options: object) -> AsyncIterator[SurfaceClient]:
    """A SurfaceClient on the pool's surface modem, delivering while the block runs."""
    options.setdefault("rng", random.Random(7))
    client = SurfaceClient(pool.surface, ROBOT, KEY, pool.store, **options)  # type: ignore[arg-type]
    task = asyncio.create_task(client.run())
    try:
        yield client
    finally:
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)


@pytest.fixture(autouse=True)
def _no_stray_threads() -> Iterator[None]:
    yield
    alive = [t.name for t in threading.enumerate() if t.name.startswith("nanomodem-rx")]
    assert alive == [], f"want reader threads stopped, got {alive}"


def test_a_command_gets_its_ack_status_and_range(tmp_path: Path) -> None:
    async def main() -> tuple[object, ...]:
        async with pool_of(tmp_path) as pool, client_of(pool) as client:
            order = await client.send(DepthCommand(1.5))
            assert pool.robot is not None
            return order, pool.robot, client.stats

    order, robot, stats = run(main)
    assert order.outcome is Outcome.EXECUTED and order.numbers == [1], f"got {order}"
    assert order.reply is not None and order.reply.seq == frames.make_seq(1, 1)
    assert order.reply.ack and order.reply.status == ROBOT_STATUS, f"got {order.reply}"
    assert order.range_m is not None and abs(order.range_m - DISTANCE_M) < RANGE_TOL_M
    assert (order.attempts, order.transmissions) == (1, 1), "want 1 attempt on a clean channel"
    # 10-byte command 0.43 s + d/c, the robot's 0.2 s (its modem acks meanwhile), 19-byte reply
    # 0.5425 s + d/c; and the serial lines at 9600 Bd: "$M00710" + 10 bytes (17) into the surface
    # modem before the packet leaves, "#U10" + 10 + CR LF (16) out of the robot's before its
    # driver has the frame, "$U00019" + 19 (26) into the robot's before the reply leaves, and
    # "#U19" + 19 + CR LF (25) out of the surface modem: 84 bytes, 87.5 ms.
    want_s = 0.43 + REPLY_DELAY_S + 0.5425 + 2 * DISTANCE_M / 1500.0 + (17 + 16 + 26 + 25) * BYTE_S
    elapsed = order.ended_s - order.submitted_s
    assert want_s <= elapsed < want_s + 0.01, f"want ~{want_s:.3f} s, got {elapsed}"
    assert robot.executed == [DepthCommand(1.5)], f"got {robot.executed}"
    assert (stats.submitted, stats.transmissions, stats.retries) == (1, 1, 0), f"got {stats}"
    line = order_line(order)
    want = (  # the 1.279 s above, to 0.1 s
        "#1 depth 1.5 m: executed | depth 1.02 m heading 90.0 deg mode HOLD failsafes none "
        "supply 12.1 V | range 14.2 m | 1 attempt, 1.3 s"
    )
    assert line == want, f"want {want!r}, got {line!r}"


def test_a_report_s_longer_reply_is_waited_for_and_not_taken_for_a_slow_link(
    tmp_path: Path,
) -> None:
    async def main() -> tuple[list[Order], Order, RetryTimer, float]:
        async with pool_of(tmp_path) as pool, client_of(pool) as client:
            polls = [await client.send(StatusCommand()) for _ in range(8)]
            srtt_s = client.timer.srtt_s
            assert srtt_s is not None
            return polls, await client.send(ReportCommand()), client.timer, srtt_s

    polls, order, timer, srtt_s = run(main)
    assert all(p.attempts == 1 for p in polls)
    # 8 short round trips: the timeout is at its 1 s floor, less than the report's reply takes
    # (0.2 s at the robot, 0.7675 s of air time, the serial lines): waited for all the same.
    assert timer.timeout_s == 1.0
    assert order.outcome is Outcome.EXECUTED and order.reply is not None
    assert (order.attempts, order.transmissions) == (1, 1), f"got {order}"
    assert order.reply.report == frames.Report()  # the test robot's link reports the default
    # 8-byte command "$M00708" + 8 (15), "#U08" + 8 + CR LF (14), "$U00037" + 37 (44) and
    # "#U37" + 37 + CR LF (43) on the serial lines at 9600 Bd
    want_s = 0.405 + 0.2 + 0.7675 + 2 * DISTANCE_M / 1500.0 + (15 + 14 + 44 + 43) * BYTE_S
    elapsed = order.ended_s - order.submitted_s
    assert want_s - 1e-9 <= elapsed < want_s + 0.01, f"want ~{want_s:.3f} s, got {elapsed}"
    # The round trip learnt from it is the short replies' one, not 0.225 s longer.
    assert timer.srtt_s == pytest.approx(srtt_s, abs=0.005)


def test_a_refused_command_gets_its_nak(tmp_path: Path) -> None:
    async def main() -> Order:
        async with pool_of(tmp_path) as pool, client_of(pool) as client:
            return await client.send(DepthCommand(12.0))

    order = run(main)
    assert order.outcome is Outcome.REFUSED, f"want a NAK, got {order}"
    assert order.reason is NakReason.OUT_OF_RANGE, f"got {order.reason}"
    assert order_line(order).startswith("#1 depth 12 m: refused (NAK OUT_OF_RANGE) | depth 1.02")


def test_30_percent_loss_every_command_executes_once(tmp_path: Path) -> None:
    commands = [DepthCommand(0.5 * i) for i in range(20)]

    async def main() -> tuple[object, ...]:
        async with pool_of(tmp_path, loss=0.3, seed=2) as pool, client_of(pool) as client:
            orders = [await client.send(cmd) for cmd in commands]
            assert pool.robot is not None
            return orders, pool.robot, client.stats, client.sent_frames

    orders, robot, stats, sent_frames = run(main)
    assert [o.outcome for o in orders] == [Outcome.EXECUTED] * 20, [o.outcome for o in orders]
    assert robot.executed == commands, f"want each once, in order, got {robot.executed}"
    # The loss really bit: retries happened, each retry a new frame (fresh attempt number) ...
    assert stats.retries >= 5, f"want several retries at 30 % loss, got {stats.retries}"
    assert robot.link.stats.retries >= 1, "want the robot to have answered some retries"
    seqs = [frames.decode_command(f, KEY, ROBOT)[0] for f in sent_frames]
    assert len(set(seqs)) == len(seqs) == stats.transmissions, "want every transmission new"
    # ... executed once per command number.
    numbers = [frames.split_seq(seq)[0] for seq in robot.executed_seqs]
    assert numbers == sorted(set(numbers)) and len(numbers) == 20, f"got {numbers}"


def test_seq_is_saved_before_sending_and_survives_a_new_client(tmp_path: Path) -> None:
    async def main() -> tuple[object, ...]:
        async with pool_of(tmp_path) as pool:
            async with client_of(pool) as first:
                for _ in range(3):
                    await first.send(HoldCommand())
            # A restarted console: new client, new store object on the same file.
            pool.store = SequenceStore(pool.store.path)
            async with client_of(pool) as second:
                order = await second.send(HoldCommand())
            assert pool.robot is not None
            return order, pool.robot

    order, robot = run(main)
    assert order.numbers == [4], f"want number 4 after 3 sends, got {order.numbers}"
    assert order.outcome is Outcome.EXECUTED, f"want the robot to accept number 4, got {order}"
    assert [frames.split_seq(s)[0] for s in robot.executed_seqs] == [1, 2, 3, 4]
    # When the robot executed number n, the surface had already saved it (with its last attempt).
    want = [frames.make_seq(n, frames.MAX_ATTEMPTS - 1) for n in (1, 2, 3, 4)]
    assert robot.stored_at_arrival == want, f"want {want}, got {robot.stored_at_arrival}"


def test_a_forged_reply_is_ignored(tmp_path: Path) -> None:
    async def main() -> Order:
        async with pool_of(tmp_path, forge_first=True) as pool, client_of(pool) as client:
            return await client.send(StatusCommand())

    order = run(main)
    assert order.reply is not None, "want the genuine reply after the forged one"
    assert order.reply.status.depth_m == 1.02, f"want genuine depth 1.02, got {order.reply}"
    assert order.attempts == 1, f"got {order.attempts}"


def test_garbage_and_other_replies_in_the_queue_are_ignored(tmp_path: Path) -> None:
    async def main() -> tuple[object, ...]:
        async with pool_of(tmp_path) as pool:
            queue = pool.surface.received()
            seq = frames.make_seq(1, 1)
            genuine_old = frames.encode_reply(
                frames.make_seq(9, 0), True, None, ROBOT_STATUS, KEY, ROBOT
            )
            other_robot = frames.encode_reply(seq, True, None, ROBOT_STATUS, KEY, ROBOT + 1)
            wrong_key = frames.encode_reply(seq, True, None, ROBOT_STATUS, WRONG_KEY, ROBOT)
            for payload in (b"\x00garbage\r\n$", genuine_old, other_robot, wrong_key, b"\xff\xff"):
                queue.put_nowait(Received("unicast", None, payload))
            async with client_of(pool) as client:
                order = await client.send(StatusCommand())
            return order, queue.qsize()

    order, left_n = run(main)
    assert order.outcome is Outcome.EXECUTED and order.reply is not None
    assert order.reply.seq == frames.make_seq(1, 1), f"got {order.reply}"
    assert order.attempts == 1, f"want the real reply at the first attempt, got {order.attempts}"
    assert left_n == 0, f"want the queue drained, {left_n} left"


def test_a_mute_robot_ends_unknown_after_its_retries(tmp_path: Path) -> None:
    async def main() -> tuple[object, ...]:
        async with pool_of(tmp_path, mute=True) as pool, client_of(pool, retries=2) as client:
            order = await client.send(DepthCommand(1.0))
            assert pool.robot is not None
            return order, pool.robot, client

    order, robot, client = run(main)
    assert order.outcome is Outcome.UNKNOWN and order.reply is None, f"got {order}"
    assert order.attempts == 3, f"want 1 + 2 retries, got {order.attempts}"
    assert order.range_m is not None and abs(order.range_m - DISTANCE_M) < RANGE_TOL_M
    assert robot.executed == [DepthCommand(1.0)], "want one execution: it may have been executed"
    # Retries go as pairs of copies: four retry frames. Replies (into the void): one to the lone
    # first attempt, two to each retry pair heard whole; never more than the frames heard.
    stats = robot.link.stats
    assert (stats.retries, stats.replies_sent) == (4, 5), f"got {stats}"
    assert stats.replies_sent <= stats.frames
    assert order_line(order).startswith("#1 depth 1 m: unknown | range 14.2 m | 3 attempts,")


def test_an_unknown_is_settled_by_the_next_reply(tmp_path: Path) -> None:
    async def main() -> tuple[object, ...]:
        async with pool_of(tmp_path, mute=True) as pool, client_of(pool, retries=1) as client:
            order = await client.send(DepthCommand(1.0))
            assert order.outcome is Outcome.UNKNOWN
            assert pool.robot is not None
            pool.robot.modem.mute = False  # the water clears
            await client.until(lambda: order.executed is not None)
            return order, client

    order, client = run(main)
    assert order.outcome is Outcome.EXECUTED and order.settled_by == 2, f"got {order}"
    polls = [o for o in client.dispatcher.orders if o.internal]
    assert [type(o.command) for o in polls] == [StatusCommand], "want one status poll to settle"


def test_no_robot_at_all_gives_up_on_modem_timeouts(tmp_path: Path) -> None:
    async def main() -> Order:
        async with pool_of(tmp_path, robot=False) as pool, client_of(pool, retries=1) as client:
            return await client.send(StatusCommand())

    order = run(main)
    assert (order.reply, order.range_m, order.attempts) == (None, None, 2), f"got {order}"
    # Each attempt ends with the modem's #TO 4 s after its 0.405 s packet; the retry, after a
    # random pause of at most 1 s, first puts an unacknowledged copy in the water (0.455 s).
    # Serial time at 9600 Bd: per acknowledged copy "$M00708" + 8 bytes (15) in before the packet
    # leaves and "#TO" CR LF (5) out; the unacknowledged copy's 15 in and its "$U00708" CR LF
    # (9) out before the driver waits out its air time: 2 * 20 + 24 = 64 bytes, 66.7 ms.
    serial_s = (2 * (15 + 5) + 15 + 9) * BYTE_S
    # The pause is the client's seeded draw (client_of: random.Random(7)), after one failure.
    pause_s = RetryTimer.pause_s(1, random.Random(7))
    want_s = 2 * 4.405 + 0.455 + serial_s + pause_s
    elapsed = order.ended_s - order.submitted_s
    assert want_s <= elapsed < want_s + 0.01, f"want ~{want_s:.3f} s, got {elapsed}"


def test_link_errors_count_as_failed_attempts(tmp_path: Path) -> None:
    async def main() -> tuple[object, ...]:
        async with pool_of(tmp_path) as pool:
            await pool.surface.close()  # unplugged: every command raises LinkError
            async with client_of(pool, retries=3) as client:
                order = await client.send(DepthCommand(1.0))
                await asyncio.sleep(120.0)
            return order, pool.store.load(), client.stats, client.dispatcher.orders

    order, stored, stats, orders = run(main)
    assert (order.outcome, order.attempts) == (Outcome.UNKNOWN, 4), f"got {order}"
    # Each attempt waited out a reply timeout (the frame may have left before the modem failed).
    # With no round trip measured the timeout is delivery.INITIAL_TIMEOUT_S.
    assert order.ended_s - order.submitted_s >= 4 * INITIAL_TIMEOUT_S, f"got {order}"
    # Then one status poll to settle it, which went the same way, and no more polls.
    assert [(o.internal, o.outcome) for o in orders] == [
        (False, Outcome.UNKNOWN),
        (True, Outcome.UNKNOWN),
    ], orders
    assert stored == frames.make_seq(2, frames.MAX_ATTEMPTS - 1), "want numbers 1 and 2 used"
    assert stats.retries == 3 + 3, f"got {stats}"


def test_the_console_leaves_the_water_to_a_reply_s_second_copy(tmp_path: Path) -> None:
    # STOP goes as a pair; the robot hears both copies and answers twice. The status queued
    # behind it waits for the second copy instead of deafening the robot with its frame.
    async def main() -> tuple[object, ...]:
        async with pool_of(tmp_path) as pool, client_of(pool) as client:
            stop = client.submit(StopCommand())
            status = client.submit(StatusCommand())
            await client.until(client.idle)
            assert pool.robot is not None
            return stop, status, pool.robot, client, list(pool.channel.log)

    stop, status, robot, client, sent = run(main)
    assert stop.outcome is Outcome.EXECUTED and status.outcome is Outcome.EXECUTED
    assert (stop.attempts, status.attempts) == (1, 1), f"got {stop.attempts}, {status.attempts}"
    replies = [t for t in sent if t.sender == ROBOT and t.packet.payload]  # not the modem's acks
    assert len(replies) == 3, "two copies to the pair, one to the lone status"
    assert client.stats.replies == 3
    first, second, _ = replies
    status_frame = [t for t in sent if t.sender == SURFACE and t.start_s > first.end_s]
    assert status_frame[0].start_s > second.end_s, (second, status_frame[0])


def test_stop_typed_behind_a_retried_command_goes_first(tmp_path: Path) -> None:
    async def main() -> tuple[object, ...]:
        async with pool_of(tmp_path) as pool, client_of(pool) as client:
            pool.channel.add_silence(pool.loop.time(), 10.0)
            accel = client.submit(AccelCommand(0.006, 0.0))
            depth = client.submit(DepthCommand(1.5))
            await asyncio.sleep(10.0)
            stop = client.submit(StopCommand())
            await client.until(client.idle)
            assert pool.robot is not None
            return accel, depth, stop, pool.robot

    accel, depth, stop, robot = run(main)
    assert robot.executed == [StopCommand()], f"want only STOP executed, got {robot.executed}"
    assert stop.outcome is Outcome.EXECUTED and stop.attempts == 1, f"got {stop}"
    assert stop.transmissions == 2, "an urgent attempt is a pair of copies"
    assert accel.outcome is Outcome.SUPERSEDED and accel.attempts >= 2, f"got {accel}"
    assert depth.outcome is Outcome.SUPERSEDED and depth.attempts == 0, f"got {depth}"


def test_a_command_superseded_while_its_copy_is_on_the_water_ends_there(tmp_path: Path) -> None:
    """A retry goes as a pair of copies; a newer command typed during the first copy's air time
    supersedes it: the client sends the newer one, it does not fail on the old."""

    async def main() -> tuple[object, object, object]:
        async with pool_of(tmp_path) as pool, client_of(pool) as client:
            pool.channel.add_silence(pool.loop.time(), 5.0)  # the first attempt goes unanswered
            first = client.submit(AccelCommand(0.006, 0.0))
            newer: list[object] = []
            copy = pool.surface.unicast

            async def unicast(address: int, frame: bytes) -> None:
                if not newer:  # the retry's unacknowledged copy: type the newer command now
                    newer.append(client.submit(AccelCommand(0.0, 0.006)))
                await copy(address, frame)

            pool.surface.unicast = unicast  # type: ignore[method-assign]
            await client.until(client.idle)
            assert pool.robot is not None and newer
            return first, newer[0], pool.robot

    first, newer, robot = run(main)
    assert first.outcome is Outcome.SUPERSEDED, f"got {first}"  # type: ignore[attr-defined]
    assert newer.outcome is Outcome.EXECUTED, f"got {newer}"  # type: ignore[attr-defined]
    assert robot.executed[-1] == AccelCommand(0.0, 0.006), f"got {robot.executed}"


def test_surface_unacknowledged_goes_out_as_an_emergency_broadcast(tmp_path: Path) -> None:
    # The robot's modem came back from a brown-out with another address: unicasts to 7 find
    # nobody, but a broadcast reaches it, and its reply (a unicast to the surface) comes back.
    async def main() -> tuple[object, ...]:
        async with pool_of(tmp_path, robot_modem_address=9) as pool, client_of(pool) as client:
            order = client.submit(SurfaceCommand())
            await client.until(lambda: not order.outcome.live)
            assert pool.robot is not None
            return order, client.stats, pool.robot

    order, stats, robot = run(main)
    assert stats.broadcasts == 1, f"want one broadcast copy, got {stats}"
    assert order.outcome is Outcome.EXECUTED and order.attempts == 2, f"got {order}"
    assert robot.executed == [SurfaceCommand()], f"want it executed once, got {robot.executed}"
    assert frames.split_seq(robot.executed_seqs[0]) == (1, 5), "the broadcast's attempt number"


# --- the console over a real pty, in real time ----------------------------------------------------


def _key_file(tmp_path: Path) -> Path:
    path = tmp_path / "link.key"
    path.write_text(KEY.hex() + "\n")
    path.chmod(0o600)
    return path


def _on_pty(tmp_path: Path, words: list[str]) -> tuple[int, Robot, int]:
    """surface_main(--port <pty> ... words) in a worker thread against the robot; real time."""

    async def main() -> tuple[int, Robot, int]:
        loop = asyncio.get_running_loop()
        channel = AcousticChannel(np.random.default_rng(1), loop.call_at, loop.time)
        surface_sim = SimNanomodem(SURFACE, channel, lambda: SURFACE_AT, loop.time)
        bridge = open_pty_modem(surface_sim, loop)
        robot_sim = SimNanomodem(ROBOT, channel, lambda: ROBOT_AT, loop.time)
        seq_file = tmp_path / "surface.seq"
        robot = make_robot(Nanomodem(robot_sim), tmp_path, SequenceStore(seq_file))
        task = asyncio.create_task(robot.link.run())
        argv = ["--port", bridge.path, "--robot", str(ROBOT), "--key", str(_key_file(tmp_path))]
        argv += ["--seq-file", str(seq_file), *words]
        try:
            # surface_main runs its own asyncio.run: give it a thread of its own.
            code = await asyncio.to_thread(surface_main, argv)
        finally:
            task.cancel()
            await asyncio.gather(task, return_exceptions=True)
            bridge.close()
        return code, robot, SequenceStore(seq_file).load()

    return asyncio.run(asyncio.wait_for(main(), timeout=8.0))


def test_one_shot_status_over_a_pty(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, robot, stored = _on_pty(tmp_path, ["status"])
    out, err = capsys.readouterr()
    assert code == 0, f"want exit 0 on ACK, got {code}; stderr {err!r}"
    want = re.compile(
        r"#1 status: executed \| depth 1\.02 m heading 90\.0 deg mode HOLD failsafes none "
        r"supply 12\.1 V \| range (\d+\.\d) m \| 1 attempt, (\d+\.\d) s\n"
    )
    match = want.fullmatch(out)
    assert match is not None, f"want one line matching {want.pattern!r}, got {out!r}"
    # Real time: the loop's lag is not time of flight (the modem reports the channel's), so the
    # range is the true 14.22 m to the modem's 0.047 m and the console's 0.1 m.
    assert abs(float(match[1]) - DISTANCE_M) <= 0.3, f"want {DISTANCE_M:.2f} m, got {match[1]} m"
    # At the least: the 8-byte command 0.405 s, the robot's 0.2 s, the 19-byte reply 0.5425 s,
    # 2 d/c = 0.019 s, and 80 bytes at 9600 Bd = 0.083 s ("$M00708" + 8 = 15 in at the surface,
    # "#U08" + 8 + CR LF = 14 out at the robot, "$U00019" + 19 = 26 in there, "#U19" + 19 +
    # CR LF = 25 out at the surface): 1.250 s, printed 1.2; scheduling latency adds to it.
    assert 1.2 <= float(match[2]) < 3.0, f"want ~1.25 s for the exchange, got {match[2]} s"
    assert err == "", f"want nothing on stderr, got {err!r}"
    assert robot.executed == [StatusCommand()], f"got {robot.executed}"
    assert stored == frames.make_seq(1, frames.MAX_ATTEMPTS - 1), f"want number 1, got {stored}"


def test_one_shot_nak_exits_1(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, robot, _ = _on_pty(tmp_path, ["depth", "12"])
    out, _ = capsys.readouterr()
    assert code == 1, f"want exit 1 on NAK, got {code}"
    assert out.startswith("#1 depth 12 m: refused (NAK OUT_OF_RANGE) | "), f"got {out!r}"
    assert robot.executed == [DepthCommand(12.0)], f"got {robot.executed}"


def test_interactive_session_over_a_pty(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr("sys.stdin", io.StringIO("help\ndepth deep\n\nrotate -45\nquit\nstatus\n"))
    code, robot, stored = _on_pty(tmp_path, [])
    out, err = capsys.readouterr()
    assert code == 0, f"want exit 0 after quit, got {code}; stderr {err!r}"
    assert robot.executed == [RotateCommand(-45.0)], f"want the rotate, got {robot.executed}"
    assert stored == frames.make_seq(1, frames.MAX_ATTEMPTS - 1), f"want number 1, got {stored}"
    assert "motors N=T" in out, f"want the help listing, got {out!r}"
    assert "#1 rotate -45 deg: queued" in out, f"got {out!r}"
    assert "#1 rotate -45 deg: executed | " in out, f"got {out!r}"
    want_err = "depth: M 'deep' is not a number; syntax: depth M  (M: 0..65.535 m, positive down)\n"
    assert err == want_err, f"want {want_err!r}, got {err!r}"
    alive = [t.name for t in threading.enumerate() if t.name == "surface-console"]
    assert alive == [], f"want the console thread ended, got {alive}"


class FakeDeadModem:
    """A serial device that takes every byte and never answers (modem unpowered, wrong port)."""

    def write(self, data: bytes) -> None:
        pass

    def read_available(self) -> bytes:
        return b""

    def set_listener(self, listener: Callable[[], None] | None) -> None:
        pass


def test_a_port_with_no_modem_behind_it_fails_with_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    async def main() -> tuple[int, str]:
        bridge = open_pty_modem(FakeDeadModem(), asyncio.get_running_loop())
        argv = ["--port", bridge.path, "--robot", "7", "--key", str(_key_file(tmp_path))]
        argv += ["--seq-file", str(tmp_path / "surface.seq"), "status"]
        try:
            return await asyncio.to_thread(surface_main, argv), bridge.path
        finally:
            bridge.close()

    code, path = asyncio.run(asyncio.wait_for(main(), timeout=5.0))
    out, err = capsys.readouterr()
    assert code == 2, f"want exit 2, got {code}"
    assert out == "", f"want nothing on stdout, got {out!r}"
    want = f"zodiaq-fw surface: modem on {path} does not answer $? ("
    assert err.startswith(want) and err.count("\n") == 1, f"want {want!r}..., got {err!r}"
    assert SequenceStore(tmp_path / "surface.seq").load() == 0, "want no seq used"


def test_emergency_is_one_broadcast_frame(tmp_path: Path) -> None:
    async def main() -> tuple[object, ...]:
        async with pool_of(tmp_path, robot=False) as pool, client_of(pool) as client:
            order = await client.send(SurfaceCommand(), broadcast=True)
            return order, client.stats

    order, stats = run(main)
    assert stats.broadcasts == 1 and order.transmissions == 1, f"got {stats}, {order}"
    assert order.outcome is Outcome.UNKNOWN and order.attempts == 1, f"got {order}"
