"""The robot's end of the link: execute once, answer each fresh attempt, silence for the rest."""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Literal

import pytest

from hw_sim.vtime import VirtualTimeLoop
from zodiaq_fw.command_link import (
    PAIR_WAIT_S,
    REPLY_DELAY_S,
    CommandLink,
    ScheduledReply,
    pair_wait_s,
)
from zodiaq_fw.drivers.nanomodem import ModemStatus
from zodiaq_fw.drivers.nanomodem_protocol import Received, air_time_s
from zodiaq_fw.errors import AuthError
from zodiaq_fw.hal import InlineBusWorker
from zodiaq_fw.link.auth import compute_tag
from zodiaq_fw.link.commands import (
    Command,
    DepthCommand,
    NakReason,
    ReportCommand,
    StatusCommand,
    StopCommand,
    SurfaceCommand,
)
from zodiaq_fw.link.frames import (
    BROADCAST,
    REPLY_LEN,
    REPORT_REPLY_LEN,
    History,
    MotorVerdict,
    Reply,
    Report,
    Status,
    decode_reply,
    encode_command,
    make_seq,
)
from zodiaq_fw.link.keyfile import SequenceStore

KEY = bytes(range(32))
ROBOT = 7
SURFACE = 1
STATUS = Status(depth_m=1.0, heading_deg=90.0, mode=1, failsafes=0, supply_v=12.0)
NOW_S = 12.5


class FakeModem:
    """Records unicasts with their start and end (loop time); a transmission takes its air time."""

    def __init__(self) -> None:
        self.up = True
        self.address = ROBOT  # what `$?` reports
        self.sent: list[tuple[float, float, int, bytes]] = []
        self.queue: asyncio.Queue[Received] = asyncio.Queue()

    async def open(self) -> None:
        pass

    async def close(self) -> None:
        pass

    def received(self) -> asyncio.Queue[Received]:
        return self.queue

    async def status(self) -> ModemStatus:
        return ModemStatus(self.address, 12.0)

    async def unicast(self, addr: int, payload: bytes) -> None:
        loop = asyncio.get_running_loop()
        start_s = loop.time()
        await asyncio.sleep(air_time_s(len(payload)))
        self.sent.append((start_s, loop.time(), addr, payload))


Save = Callable[[Callable[[int], None], int], Awaitable[None]]


def make_link(
    store: SequenceStore,
    executed: list[Command],
    modem: FakeModem | None = None,
    save: Save | None = None,
    report: Callable[[], Report] = Report,
) -> CommandLink:
    def execute(cmd: Command) -> NakReason | None:
        executed.append(cmd)
        return (
            NakReason.OUT_OF_RANGE if isinstance(cmd, DepthCommand) and cmd.depth_m > 2.5 else None
        )

    return CommandLink(
        modem=modem,  # type: ignore[arg-type]  # a FakeModem, or None: handle() never uses it
        key=KEY,
        robot_address=ROBOT,
        surface_address=SURFACE,
        sequence=store,
        execute=execute,
        status=lambda: STATUS,
        save=save or InlineBusWorker().call,
        report=report,
    )


def cmd_frame(cmd: Command, number: int, attempt: int = 0, address: int = ROBOT) -> bytes:
    return encode_command(cmd, make_seq(number, attempt), KEY, address)


def handle(
    link: CommandLink, frame: bytes, now_s: float = NOW_S, broadcast: bool = False
) -> ScheduledReply | None:
    return asyncio.run(link.handle(frame, now_s, broadcast=broadcast))


def answer(link: CommandLink, frame: bytes, now_s: float = NOW_S, broadcast: bool = False) -> Reply:
    scheduled = handle(link, frame, now_s, broadcast)
    assert scheduled is not None, "want an answer, got silence"
    return decode_reply(scheduled.frame, KEY, ROBOT)


@pytest.fixture
def store(tmp_path: Path) -> SequenceStore:
    return SequenceStore(tmp_path / "robot.seq")


# ---- handle(): verdicts, persistence, history --------------------------------------------------


def test_new_number_runs_once_and_a_fresh_attempt_gets_the_same_verdict(
    store: SequenceStore,
) -> None:
    executed: list[Command] = []
    link = make_link(store, executed)
    first = answer(link, cmd_frame(DepthCommand(1.5), 1, 0))
    assert (first.ack, first.seq) == (True, make_seq(1, 0)), f"got {first}"
    retry = answer(link, cmd_frame(DepthCommand(1.5), 1, 1))
    assert (retry.ack, retry.seq) == (True, make_seq(1, 1)), "a retry's answer echoes its seq"
    assert executed == [DepthCommand(1.5)], f"want one execution, got {executed}"
    assert store.load() == make_seq(1, 0), "a retry is not persisted"
    stats = link.stats
    assert (stats.executed, stats.retries, stats.stale) == (1, 1, 0), f"got {stats}"
    assert list(link.executed_log) == [(1, make_seq(1, 0), NOW_S)]


@pytest.mark.parametrize(
    ("cmd", "want_reason"), [(DepthCommand(1.5), None), (DepthCommand(9.0), NakReason.OUT_OF_RANGE)]
)
def test_1000_replays_of_any_frame_get_no_answer_and_the_next_attempt_does(
    store: SequenceStore, cmd: Command, want_reason: NakReason | None
) -> None:
    executed: list[Command] = []
    link = make_link(store, executed)
    sent = [cmd_frame(cmd, 1, 0), cmd_frame(cmd, 1, 1)]
    for frame in sent:
        assert handle(link, frame) is not None
    for frame in sent:
        got = [handle(link, frame) for _ in range(1000)]
        assert got == [None] * 1000, f"{sum(g is not None for g in got)} replays answered"
    reply = answer(link, cmd_frame(cmd, 1, 2))
    assert (reply.reason, reply.seq) == (want_reason, make_seq(1, 2)), f"got {reply}"
    assert executed == [cmd], f"want one execution, got {executed}"
    assert (link.stats.stale, link.stats.retries) == (2000, 2), f"got {link.stats}"


def test_report_replies_carry_the_report_of_the_moment_and_the_rest_stay_short(
    store: SequenceStore,
) -> None:
    now = [Report(failed_motors=frozenset({5}), suspect=0)]
    link = make_link(store, [], report=lambda: now[0])
    status = handle(link, cmd_frame(StatusCommand(), 1))
    assert status is not None and len(status.frame) == REPLY_LEN
    first = handle(link, cmd_frame(ReportCommand(), 2))
    assert first is not None and len(first.frame) == REPORT_REPLY_LEN
    assert decode_reply(first.frame, KEY, ROBOT).report == now[0]
    # A retry (the first reply was lost) reports what holds when it is answered.
    now[0] = Report(
        failed_motors=frozenset({5, 8}), motors=((MotorVerdict.OK, 1.0),) * 12, suspect=3
    )
    retry = answer(link, cmd_frame(ReportCommand(), 2, 1))
    assert retry.ack and retry.report == now[0]
    assert answer(link, cmd_frame(DepthCommand(1.0), 3)).report is None


def test_a_nak_is_kept_across_retries(store: SequenceStore) -> None:
    link = make_link(store, [])
    got = [answer(link, cmd_frame(DepthCommand(9.0), 1, a)).reason for a in range(16)]
    assert got == [NakReason.OUT_OF_RANGE] * 16, f"got {got}"


def test_forged_garbage_and_other_version_frames_get_silence(store: SequenceStore) -> None:
    executed: list[Command] = []
    link = make_link(store, executed)
    assert handle(link, cmd_frame(StatusCommand(), 1), now_s=1.0) is not None
    v1 = bytes([0x41]) + cmd_frame(StatusCommand(), 2)[1:]  # version 1 header
    forged = encode_command(DepthCommand(2.0), make_seq(3, 0), bytes(32), ROBOT)  # wrong key
    other_robot = cmd_frame(DepthCommand(2.0), 4, address=ROBOT + 1)
    for frame in (v1, forged, other_robot, b"\x00\x01", b"$#\r\n" * 8):
        assert handle(link, frame, now_s=5.0) is None, frame
    assert (len(executed), link.stats.rejected) == (1, 5), f"got {link.stats}"
    assert link.last_contact_s == 1.0, "only fresh authentic frames are contact"


def test_contact_is_new_or_retry_not_stale(store: SequenceStore) -> None:
    link = make_link(store, [])
    handle(link, cmd_frame(StatusCommand(), 1, 0), now_s=1.0)
    handle(link, cmd_frame(StatusCommand(), 1, 1), now_s=2.0)
    assert link.last_contact_s == 2.0, f"want the retry's time, got {link.last_contact_s}"
    handle(link, cmd_frame(StatusCommand(), 1, 1), now_s=3.0)
    assert link.last_contact_s == 2.0, f"a replay counted as contact: {link.last_contact_s}"


def test_after_a_restart_retries_of_the_stored_number_are_stale(store: SequenceStore) -> None:
    assert handle(make_link(store, []), cmd_frame(DepthCommand(1.5), 41)) is not None
    executed: list[Command] = []
    rebooted = make_link(SequenceStore(store.path), executed)
    for attempt in (0, 1, 15):
        got = handle(rebooted, cmd_frame(DepthCommand(1.5), 41, attempt))
        assert got is None, f"attempt {attempt} at the stored number answered"
    assert executed == [] and rebooted.stats.stale == 3
    reply = answer(rebooted, cmd_frame(DepthCommand(1.2), 42))
    assert reply.ack and reply.history == History(0, 0), f"nothing known at 41: got {reply}"


def test_replies_carry_the_history_of_the_numbers_before(store: SequenceStore) -> None:
    link = make_link(store, [])
    handle(link, cmd_frame(DepthCommand(1.5), 1))
    handle(link, cmd_frame(DepthCommand(9.0), 2))  # NAK: not executed
    reply = answer(link, cmd_frame(StatusCommand(), 4))  # 3 never arrived
    assert reply.history == History(executed=0b100, known=3), f"got {reply.history}"
    assert reply.history.last_executed(4) == 1 and reply.last_executed == 4

    rebooted = make_link(SequenceStore(store.path), [])
    handle(rebooted, cmd_frame(StatusCommand(), 5))
    got = answer(rebooted, cmd_frame(StatusCommand(), 7)).history
    assert got == History(executed=0b10, known=2), f"want 5 run, 6 not, 4 unknown; got {got}"


def test_a_seq_that_cannot_be_saved_is_not_run(store: SequenceStore) -> None:
    executed: list[Command] = []
    calls: list[int] = []

    async def failing_once(save: Callable[[int], None], seq: int) -> None:
        calls.append(seq)
        if len(calls) == 1:
            raise AuthError("sequence file: disk full")
        save(seq)

    link = make_link(store, executed, save=failing_once)
    assert handle(link, cmd_frame(StopCommand(), 1, 0)) is None
    assert executed == [], "acted without a durable seq"
    assert answer(link, cmd_frame(StopCommand(), 1, 1)).ack, "the next attempt is still NEW"
    assert executed == [StopCommand()] and store.load() == make_seq(1, 1)


def test_broadcast_surface_is_obeyed_and_answered_by_unicast(store: SequenceStore) -> None:
    executed: list[Command] = []
    link = make_link(store, executed)
    handle(link, cmd_frame(StatusCommand(), 1))
    surface = cmd_frame(SurfaceCommand(), 2, 1, address=BROADCAST)
    reply = answer(link, surface, broadcast=True)  # decodes with the robot's own address
    assert reply.ack and reply.seq == make_seq(2, 1) and reply.history == History(1, 1)
    assert executed == [StatusCommand(), SurfaceCommand()]
    assert handle(link, surface, broadcast=True) is None, "same number space, same guard"


def test_broadcast_domain_is_kept_apart(store: SequenceStore) -> None:
    executed: list[Command] = []
    link = make_link(store, executed)
    unicast_surface = cmd_frame(SurfaceCommand(), 1)
    broadcast_surface = cmd_frame(SurfaceCommand(), 2, address=BROADCAST)
    body = bytes([0x83]) + make_seq(3, 0).to_bytes(3, "big")  # STOP in the broadcast domain
    broadcast_stop = body + compute_tag(KEY, BROADCAST, body)
    assert handle(link, unicast_surface, broadcast=True) is None
    assert handle(link, broadcast_surface, broadcast=False) is None
    assert handle(link, broadcast_stop, broadcast=True) is None
    assert executed == [] and link.stats.rejected == 3, f"got {executed}, {link.stats}"


@pytest.mark.parametrize(
    ("cmd", "attempt", "want_delay_s"),
    [
        (StopCommand(), 0, PAIR_WAIT_S),
        (StopCommand(), 1, REPLY_DELAY_S),
        (SurfaceCommand(), 2, PAIR_WAIT_S),
        (DepthCommand(1.0), 0, pair_wait_s(10)),
        (DepthCommand(1.0), 3, REPLY_DELAY_S),
        (StatusCommand(), 2, PAIR_WAIT_S),
    ],
)
def test_only_even_copies_are_held(
    store: SequenceStore, cmd: Command, attempt: int, want_delay_s: float
) -> None:
    scheduled = handle(make_link(store, []), cmd_frame(cmd, 1, attempt))
    assert scheduled is not None
    got = scheduled.send_at_s - NOW_S
    assert got == pytest.approx(want_delay_s), f"{cmd} attempt {attempt}: want {want_delay_s}"


def test_pair_wait_covers_the_odd_copy_and_its_modem_ack() -> None:
    assert PAIR_WAIT_S == pytest.approx(0.2 + 0.405 + 0.105 + 0.1), f"got {PAIR_WAIT_S}"


# ---- run(): the reply schedule on a modem ------------------------------------------------------


Kind = Literal["broadcast", "unicast"]


def serve(
    link: CommandLink, modem: FakeModem, arrivals: list[tuple[float, Kind, bytes]], until_s: float
) -> None:
    """Run the link in virtual time; each (t_s, kind, payload) is heard at t_s."""
    loop = VirtualTimeLoop()

    async def main() -> None:
        task = asyncio.create_task(link.run())
        for t_s, kind, payload in arrivals:
            packet = Received(kind, SURFACE if kind == "broadcast" else None, payload)
            loop.call_at(t_s, modem.queue.put_nowait, packet)
        await asyncio.sleep(until_s)
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task

    try:
        loop.run_until_complete(main())
    finally:
        loop.close()


def test_a_pair_heard_whole_gets_its_reply_twice_echoing_the_odd_copy(
    store: SequenceStore,
) -> None:
    executed: list[Command] = []
    modem = FakeModem()
    link = make_link(store, executed, modem)
    even, odd = cmd_frame(StopCommand(), 1, 0), cmd_frame(StopCommand(), 1, 1)
    odd_at_s = 1.0 + air_time_s(len(even)) + 0.06  # right behind the even copy
    serve(link, modem, [(1.0, "unicast", even), (odd_at_s, "unicast", odd)], until_s=10.0)
    assert executed == [StopCommand()], f"got {executed}"
    # Two frames heard, two replies: the held reply to the even copy was never sent.
    assert len(modem.sent) == 2, f"want the reply twice, got {len(modem.sent)}"
    (start_s, end_s, addr, payload), (again_s, _, again_addr, again) = modem.sent
    reply = decode_reply(payload, KEY, ROBOT)
    assert (addr, reply.seq, reply.ack) == (SURFACE, make_seq(1, 1), True), f"got {reply}"
    assert (again_addr, again) == (addr, payload), "the second copy is the same reply"
    assert start_s == pytest.approx(odd_at_s + REPLY_DELAY_S), f"sent at {start_s}"
    assert again_s >= end_s, "one transmitter: the copies follow each other"
    assert link.stats.replies_sent == 2
    assert link.stats.answered_airtime_s == pytest.approx(2 * 0.5425)


def test_a_lone_odd_attempt_and_an_odd_copy_alone_get_one_reply(store: SequenceStore) -> None:
    modem = FakeModem()
    link = make_link(store, [], modem)
    arrivals: list[tuple[float, Kind, bytes]] = [
        (1.0, "unicast", cmd_frame(DepthCommand(1.5), 1, 1)),  # a lone attempt
        (5.0, "unicast", cmd_frame(DepthCommand(1.5), 1, 3)),  # a retry pair's odd copy alone
        (9.0, "unicast", cmd_frame(StatusCommand(), 2, 0)),  # an even copy, then a stranger's
        (9.5, "unicast", cmd_frame(StatusCommand(), 3, 1)),  # odd one: not its pair
    ]
    serve(link, modem, arrivals, until_s=15.0)
    seqs = [decode_reply(p, KEY, ROBOT).seq for *_, p in modem.sent]
    assert seqs == [make_seq(1, 1), make_seq(1, 3), make_seq(3, 1)], f"got {seqs}"


def test_the_second_copy_gives_way_to_a_newer_frame(store: SequenceStore) -> None:
    modem = FakeModem()
    link = make_link(store, [], modem)
    even, odd = cmd_frame(StopCommand(), 1, 0), cmd_frame(StopCommand(), 1, 1)
    odd_at_s = 1.0 + air_time_s(len(even)) + 0.06
    newer_at_s = odd_at_s + REPLY_DELAY_S + 0.1  # while the first copy is in the water
    arrivals: list[tuple[float, Kind, bytes]] = [
        (1.0, "unicast", even),
        (odd_at_s, "unicast", odd),
        (newer_at_s, "unicast", cmd_frame(StatusCommand(), 2, 1)),
    ]
    serve(link, modem, arrivals, until_s=10.0)
    seqs = [decode_reply(p, KEY, ROBOT).seq for *_, p in modem.sent]
    assert seqs == [make_seq(1, 1), make_seq(2, 1)], f"got {seqs}"


def test_an_even_copy_alone_is_answered_after_the_pair_wait(store: SequenceStore) -> None:
    modem = FakeModem()
    link = make_link(store, [], modem)
    serve(link, modem, [(1.0, "unicast", cmd_frame(SurfaceCommand(), 1, 4))], until_s=10.0)
    assert [decode_reply(p, KEY, ROBOT).seq for *_, p in modem.sent] == [make_seq(1, 4)]
    assert modem.sent[0][0] == pytest.approx(1.0 + PAIR_WAIT_S), f"sent at {modem.sent[0][0]}"


def test_replays_in_the_water_draw_no_transmission(store: SequenceStore) -> None:
    executed: list[Command] = []
    modem = FakeModem()
    link = make_link(store, executed, modem)
    frame = cmd_frame(DepthCommand(1.5), 1)
    arrivals: list[tuple[float, Kind, bytes]] = [(1.0, "unicast", frame)]
    arrivals += [(2.0 + 0.5 * i, "unicast", frame) for i in range(1000)]
    arrivals.append((600.0, "unicast", cmd_frame(DepthCommand(1.5), 1, 1)))
    serve(link, modem, arrivals, until_s=700.0)
    seqs = [decode_reply(p, KEY, ROBOT).seq for *_, p in modem.sent]
    assert seqs == [make_seq(1, 0), make_seq(1, 1)], f"got {seqs}"
    assert executed == [DepthCommand(1.5)]


def test_a_newer_reply_replaces_a_held_one_and_replies_never_overlap(store: SequenceStore) -> None:
    modem = FakeModem()
    link = make_link(store, [], modem)
    arrivals: list[tuple[float, Kind, bytes]] = [
        (1.0, "unicast", cmd_frame(DepthCommand(1.5), 1, 1)),
        (1.1, "unicast", cmd_frame(StatusCommand(), 2, 1)),  # replaces 1's reply, due at 1.2
        (1.4, "unicast", cmd_frame(StatusCommand(), 3, 1)),  # due while 2's reply is in the water
    ]
    serve(link, modem, arrivals, until_s=10.0)
    replies = [decode_reply(p, KEY, ROBOT) for *_, p in modem.sent]
    assert [r.number for r in replies] == [2, 3], f"got {[r.number for r in replies]}"
    assert replies[0].history.executed_number(2, 1), "2's reply tells that 1 ran"
    (_, first_end_s, _, _), (second_start_s, _, _, _) = modem.sent
    assert second_start_s >= first_end_s, f"overlap: {first_end_s} > {second_start_s}"


def test_a_modem_that_answers_with_another_address_is_a_problem(store: SequenceStore) -> None:
    modem = FakeModem()
    link = make_link(store, [], modem)
    seen: list[str] = []
    loop = VirtualTimeLoop()

    async def main() -> None:
        task = asyncio.create_task(link.run())
        await asyncio.sleep(2.0)
        seen.append(link.problem)
        modem.address = ROBOT + 2  # swapped, or set up with another address, in mid-run
        await asyncio.sleep(2.0)
        seen.append(link.problem)
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task

    try:
        loop.run_until_complete(main())
    finally:
        loop.close()
    assert seen == ["", f"modem address {ROBOT + 2:03d}, want {ROBOT:03d}"], seen
