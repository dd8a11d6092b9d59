"""Part health: a run of failures is reported once each way, and lost after lost_after_s."""

from zodiaq_fw.control.health import DEGRADED, LOST, OK, PartHealth


def test_a_run_of_failures_is_reported_once_each_way() -> None:
    h = PartHealth()
    assert h.code(0.0) == OK and not h.succeeded(), "want nothing to recover from"
    assert [h.failed(t) for t in (1.0, 1.1, 1.2)] == [True, False, False]
    assert (h.failures, h.code(1.2)) == (3, DEGRADED)
    assert h.succeeded() and not h.succeeded()
    assert (h.failures, h.code(2.0)) == (0, OK)


def test_lost_after_failing_for_lost_after_s_and_back_on_a_success() -> None:
    h = PartHealth(lost_after_s=1.0)
    h.failed(10.0)
    h.failed(10.9)
    assert not h.lost(10.99) and h.lost(11.0) and h.code(11.0) == LOST
    h.succeeded()
    assert not h.lost(20.0)
    assert h.code(20.0, lost=True) == LOST, "want the caller's own 'lost' (sample age) honoured"
