"""The loop-stall watchdog thread on a clock the test moves (its checks run in real time)."""

import threading
import time

import pytest

from zodiaq_fw.watchdog import CHECKS_PER_TIMEOUT, LoopWatchdog

TIMEOUT_S = 0.2
CHECK_S = TIMEOUT_S / CHECKS_PER_TIMEOUT


class Clock:
    def __init__(self) -> None:
        self.now_s = 100.0

    def __call__(self) -> float:
        return self.now_s


class Stops:
    """The watchdog's stop callback: counts calls; raises while `failing`."""

    def __init__(self) -> None:
        self.calls = 0
        self.failing = False
        self.called = threading.Event()

    def __call__(self) -> None:
        self.calls += 1
        self.called.set()
        if self.failing:
            raise OSError(5, "bus gone")


@pytest.fixture
def rig():
    clock, stops = Clock(), Stops()
    dog = LoopWatchdog(stops, TIMEOUT_S, clock)
    dog.start()
    yield clock, stops, dog
    dog.close()


def _checks(n: int = 5) -> None:
    """Real time for the thread to look n times."""
    time.sleep(n * CHECK_S)


def test_a_fed_loop_is_never_stopped(rig) -> None:
    clock, stops, dog = rig
    for _ in range(10):
        clock.now_s += 0.9 * TIMEOUT_S
        dog.feed()
        _checks(1)
    assert stops.calls == 0 and not dog.take_trip()


def test_a_stall_stops_the_motors_once_and_is_taken_once(rig) -> None:
    clock, stops, dog = rig
    clock.now_s += 0.99 * TIMEOUT_S
    _checks()
    assert stops.calls == 0, "stopped before the timeout"
    clock.now_s += 0.02 * TIMEOUT_S
    assert stops.called.wait(5.0), "want the motors stopped after the timeout"
    _checks()
    assert stops.calls == 1, "want one stop for one stall, however long it lasts"
    assert dog.take_trip() and not dog.take_trip()


def test_a_second_stall_after_a_feed_stops_them_again(rig) -> None:
    clock, stops, dog = rig
    clock.now_s += 2 * TIMEOUT_S
    assert stops.called.wait(5.0)
    dog.feed()
    stops.called.clear()
    clock.now_s += 2 * TIMEOUT_S
    assert stops.called.wait(5.0), "want the second stall seen"
    assert stops.calls == 2


def test_a_failed_stop_is_tried_again_until_it_succeeds(rig) -> None:
    clock, stops, dog = rig
    stops.failing = True
    clock.now_s += 2 * TIMEOUT_S
    while stops.calls < 3:
        assert stops.called.wait(5.0)
        stops.called.clear()
    assert not dog.take_trip(), "a stop that raised is not a trip"
    stops.failing = False
    while not dog.take_trip():
        assert stops.called.wait(5.0)
        stops.called.clear()
    calls = stops.calls
    _checks()
    assert stops.calls == calls, "want no more stops once one succeeded"


def test_close_ends_the_thread() -> None:
    before = set(threading.enumerate())
    dog = LoopWatchdog(lambda: None, TIMEOUT_S, Clock())
    dog.start()
    (thread,) = set(threading.enumerate()) - before
    dog.close()
    assert not thread.is_alive()
