"""The console's delivery policy: queue order, supersession, endings, settlement, retry timing."""

from __future__ import annotations

import random

import pytest

from zodiaq_fw.link import frames, registry
from zodiaq_fw.link.commands import (
    AccelCommand,
    ClearCommand,
    Command,
    DepthCommand,
    HeadingCommand,
    NakReason,
    StatusCommand,
    StopCommand,
    ZeroDepthCommand,
)
from zodiaq_fw.link.delivery import (
    ATTEMPTS_PER_NUMBER,
    MAX_TIMEOUT_S,
    MIN_TIMEOUT_S,
    Dispatcher,
    Order,
    Outcome,
    RetryTimer,
)

STATUS = frames.Status(depth_m=1.0, heading_deg=0.0, mode=1, failsafes=0, supply_v=12.0)


def submit(d: Dispatcher, cmd: Command, now_s: float = 0.0) -> Order:
    entry = registry.entry_for(cmd)
    order, _ = d.submit(
        cmd, now_s, urgent=entry.urgent, group=entry.group, supersedes=entry.supersedes
    )
    return order


def send_once(d: Dispatcher, order: Order, number: int) -> int:
    """Begin order under number if it needs one; one attempt of one frame; returns its seq."""
    if d.needs_number(order):
        d.begin(order, number)
    d.start_attempt(order)
    return d.take_attempt(order)


def reply(seq: int, ack: bool = True, executed: int = 0, known: int = 0) -> frames.Reply:
    reason = None if ack else NakReason.OUT_OF_RANGE
    return frames.Reply(seq, ack, reason, STATUS, frames.History(executed, known))


def test_urgent_goes_first_then_fifo_then_status_last() -> None:
    d = Dispatcher(16)
    poll = submit(d, StatusCommand())
    depth = submit(d, DepthCommand(1.5))
    zero = submit(d, ZeroDepthCommand())
    clear = submit(d, ClearCommand())
    assert poll.outcome is Outcome.SUPERSEDED, "a command's reply carries the status: no poll"
    assert d.next_order() is clear
    d._end(clear, Outcome.EXECUTED, 1.0)
    assert d.next_order() is depth
    d._end(depth, Outcome.EXECUTED, 1.0)
    assert d.next_order() is zero


def test_an_unanswered_poll_is_superseded_by_the_next_command() -> None:
    d = Dispatcher(1)
    poll = submit(d, StatusCommand())
    send_once(d, poll, 1)
    d.attempt_failed(poll, 5.0)
    assert poll.outcome is Outcome.UNKNOWN
    depth = submit(d, DepthCommand(1.0))
    unknown = submit(d, ZeroDepthCommand())
    send_once(d, depth, 2)
    d.attempt_failed(depth, 9.0)
    assert poll.outcome is Outcome.SUPERSEDED, "the newer command's reply answers the poll"
    assert depth.outcome is Outcome.UNKNOWN and unknown.outcome is Outcome.QUEUED
    submit(d, StatusCommand())
    assert depth.outcome is Outcome.UNKNOWN, "only polls are answered by any reply"


def test_stop_supersedes_every_motion_command_but_not_zero_depth() -> None:
    d = Dispatcher(16)
    accel = submit(d, AccelCommand(0.006, 0.0))
    depth = submit(d, DepthCommand(1.5))
    zero = submit(d, ZeroDepthCommand())
    stop = submit(d, StopCommand())
    assert accel.outcome is Outcome.SUPERSEDED and depth.outcome is Outcome.SUPERSEDED
    assert zero.outcome is Outcome.QUEUED
    assert d.next_order() is stop


def test_a_newer_command_of_the_same_group_supersedes_only_that_group() -> None:
    d = Dispatcher(16)
    old_depth = submit(d, DepthCommand(1.5))
    heading = submit(d, HeadingCommand(90.0))
    new_depth = submit(d, DepthCommand(2.0))
    assert old_depth.outcome is Outcome.SUPERSEDED
    assert heading.outcome is Outcome.QUEUED and new_depth.outcome is Outcome.QUEUED


def test_urgent_arrival_preempts_a_command_being_retried() -> None:
    d = Dispatcher(16)
    depth = submit(d, DepthCommand(1.5))
    send_once(d, depth, 1)
    assert not d.preempted(depth)
    clear = submit(d, ClearCommand())
    assert d.preempted(depth)
    d.set_aside(depth)
    assert depth.awaiting_settlement and d.next_order() is clear


def depth_set_aside_for_clear(d: Dispatcher) -> tuple[Order, Order, int]:
    """depth sent once as number 1, then set aside for clear, sent as number 2 (its seq)."""
    depth = submit(d, DepthCommand(1.5))
    send_once(d, depth, 1)
    clear = submit(d, ClearCommand())
    d.set_aside(depth)
    return depth, clear, send_once(d, clear, 2)


def test_a_set_aside_command_not_executed_is_resent_under_a_new_number() -> None:
    d = Dispatcher(16)
    depth, clear, clear_seq = depth_set_aside_for_clear(d)
    # The reply to clear (number 2) knows number 1 and says it was not executed.
    changed = d.on_reply(reply(clear_seq, executed=0b0, known=1), 5.0)
    assert clear in changed and depth in changed
    assert clear.outcome is Outcome.EXECUTED
    assert depth.outcome is Outcome.QUEUED and depth.executed is False
    assert d.next_order() is depth and d.needs_number(depth)
    seq = send_once(d, depth, 3)
    assert frames.split_seq(seq) == (3, 1), "a lone frame goes on the odd attempt number"
    assert depth.numbers == [1, 3]


def test_a_set_aside_command_that_was_executed_ends_executed() -> None:
    d = Dispatcher(16)
    depth, _, clear_seq = depth_set_aside_for_clear(d)
    d.on_reply(reply(clear_seq, executed=0b1, known=1), 5.0)
    assert depth.outcome is Outcome.EXECUTED and depth.settled_by == 2


def test_no_number_is_ever_sent_twice_for_two_intents() -> None:
    d = Dispatcher(16)
    a = submit(d, DepthCommand(1.5))
    send_once(d, a, 1)
    with pytest.raises(ValueError):
        d.begin(submit(d, HeadingCommand(10.0)), 1)


def test_attempts_run_out_as_unknown_then_a_later_reply_settles_it() -> None:
    d = Dispatcher(3)
    depth = submit(d, DepthCommand(1.5))
    for _ in range(3):
        send_once(d, depth, 1)
        ended = d.attempt_failed(depth, 10.0)
    assert ended and depth.outcome is Outcome.UNKNOWN
    assert d.unsettled() == [depth]
    poll = submit(d, StatusCommand())
    seq = send_once(d, poll, 2)
    d.on_reply(reply(seq, executed=0b1, known=1), 20.0)
    assert depth.outcome is Outcome.EXECUTED and depth.settled_by == 2
    assert d.unsettled() == []


def test_unknown_settled_as_not_executed() -> None:
    d = Dispatcher(1)
    depth = submit(d, DepthCommand(1.5))
    send_once(d, depth, 1)
    d.attempt_failed(depth, 10.0)
    poll = submit(d, StatusCommand())
    d.on_reply(reply(send_once(d, poll, 2), executed=0, known=1), 20.0)
    assert depth.outcome is Outcome.NOT_EXECUTED


def test_a_reply_outside_the_known_window_settles_nothing() -> None:
    d = Dispatcher(1)
    depth = submit(d, DepthCommand(1.5))
    send_once(d, depth, 1)
    d.attempt_failed(depth, 10.0)
    poll = submit(d, StatusCommand())
    d.on_reply(reply(send_once(d, poll, 2), executed=0, known=0), 20.0)  # robot restarted
    assert depth.outcome is Outcome.UNKNOWN and depth.executed is None


def test_a_late_reply_to_an_earlier_attempt_ends_the_command() -> None:
    d = Dispatcher(16)
    depth = submit(d, DepthCommand(1.5))
    first = send_once(d, depth, 1)
    d.attempt_failed(depth, 4.0)
    send_once(d, depth, 1)
    d.on_reply(reply(first, ack=False), 6.0)
    assert depth.outcome is Outcome.REFUSED and depth.reason is NakReason.OUT_OF_RANGE


def test_attempts_own_two_attempt_numbers_each_and_fill_the_field() -> None:
    d = Dispatcher(ATTEMPTS_PER_NUMBER)
    stop = submit(d, StopCommand())
    d.begin(stop, 1)
    copies, lasts = [], []
    while stop.outcome.live:
        d.start_attempt(stop)
        if stop.attempts % 2 == 0:  # pairs and lone frames mixed
            copies.append(frames.split_seq(d.take_attempt(stop, copy=True))[1])
        lasts.append(frames.split_seq(d.take_attempt(stop))[1])
        d.attempt_failed(stop, 1.0)
    assert stop.attempts == ATTEMPTS_PER_NUMBER == 16
    assert lasts == list(range(1, frames.MAX_ATTEMPTS, 2)), f"got {lasts}"
    assert copies == list(range(2, frames.MAX_ATTEMPTS, 4)), f"got {copies}"
    assert stop.outcome is Outcome.UNKNOWN


def test_retry_timer_follows_the_round_trip_within_bounds() -> None:
    timer = RetryTimer()
    first = timer.timeout_s
    for _ in range(20):
        timer.sample(0.8)
    assert timer.timeout_s < first and timer.timeout_s >= MIN_TIMEOUT_S
    assert timer.timeout_s == pytest.approx(MIN_TIMEOUT_S, abs=0.2)
    for _ in range(20):
        timer.sample(2.5)
    assert timer.timeout_s > 2.5
    for _ in range(50):
        timer.sample(30.0)
    assert timer.timeout_s == MAX_TIMEOUT_S
    timer.sample(float("nan"))
    assert timer.timeout_s > 2.5


def test_retry_pauses_are_random_and_grow() -> None:
    rng = random.Random(3)
    early = [RetryTimer.pause_s(0, rng) for _ in range(200)]
    late = [RetryTimer.pause_s(4, rng) for _ in range(200)]
    assert len(set(early)) > 150, "want jitter, not a fixed pause"
    assert max(early) <= 0.5 and max(late) > 2.0


def test_an_unknown_the_robot_no_longer_remembers_is_forgotten_not_polled_for() -> None:
    d = Dispatcher(1)
    depth = submit(d, DepthCommand(1.5))
    send_once(d, depth, 1)
    d.attempt_failed(depth, 10.0)
    assert d.unsettled() == [depth]
    poll = submit(d, StatusCommand())
    # The robot restarted meanwhile: its reply to number 2 knows nothing before it, ever.
    d.on_reply(reply(send_once(d, poll, 2), known=0), 20.0)
    assert depth.outcome is Outcome.UNKNOWN and depth.executed is None
    assert d.unsettled() == [], "no reply can settle it: no more polls for it"


def test_a_set_aside_command_the_robot_cannot_report_on_ends_unknown() -> None:
    d = Dispatcher(16)
    depth, _, clear_seq = depth_set_aside_for_clear(d)
    d.on_reply(reply(clear_seq, known=0), 5.0)  # restarted: number 1 is beyond its record
    assert depth.outcome is Outcome.UNKNOWN and not depth.awaiting_settlement
    assert d.next_order() is None and d.unsettled() == []
