"""Part health: a run of failures is reported once each way, and lost after lost_after_s."""

from zodiaq_fw.control.health import DEGRADED, LOST, OK, PartHealth


def test_a_run_of_failures_is_reported_once_each_way() -> None:
    h = PartHealth()
    assert h.code(0.0) == OK and not h.succeeded(0.5), "want nothing to recover from"
    assert [h.failed(t) for t in (1.0, 1.1, 1.2)] == [True, False, False]
    assert (h.failures, h.code(1.2)) == (3, DEGRADED)
    assert h.succeeded(1.3) and not h.succeeded(1.4)
    assert (h.failures, h.code(2.0)) == (0, OK)


def test_lost_after_failing_for_lost_after_s_and_back_on_a_success() -> None:
    h = PartHealth(lost_after_s=1.0)
    h.failed(10.0)
    h.failed(10.9)
    assert not h.lost(10.99) and h.lost(11.0) and h.code(11.0) == LOST
    h.succeeded(11.5)
    assert not h.lost(20.0)
    assert h.code(20.0, lost=True) == LOST, "want the caller's own 'lost' (sample age) honoured"


def test_lost_when_runs_of_failures_fill_half_the_window() -> None:
    """Each run under lost_after_s, but failing 0.9 s of every 1.1 s: lost within the window."""
    h = PartHealth(lost_after_s=1.0, flap_window_s=10.0)
    t, lost_at = 0.0, None
    while t < 20.0 and lost_at is None:
        h.failed(t)
        for dt in (0.5, 0.9):
            if h.lost(t + dt) and lost_at is None:
                lost_at = t + dt
        h.succeeded(t + 0.9)
        if h.lost(t + 1.0) and lost_at is None:
            lost_at = t + 1.0
        t += 1.1
    assert lost_at is not None and 5.0 <= lost_at <= 7.0, lost_at
    assert h.code(lost_at) == LOST
    # Answering since: back once the failing share of the window is under half.
    assert h.lost(t + 1.0) and not h.lost(t + 6.0)


def test_a_few_short_runs_in_the_window_are_ridden_through() -> None:
    h = PartHealth(lost_after_s=1.0, flap_window_s=10.0)
    for start in (0.0, 2.0, 4.0):  # three brown-outs of 0.9 s: 27 % of the window
        h.failed(start)
        h.succeeded(start + 0.9)
        assert not h.lost(start + 0.9)
    assert h.code(5.0) == OK
