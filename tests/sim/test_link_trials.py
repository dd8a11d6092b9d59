"""Issue 7's link figures from hw_sim.link_trials: STOP first behind retried commands, replays."""

from __future__ import annotations

from pathlib import Path

from hw_sim.link_trials import replay_flood, stop_first_figures


def test_stop_queued_behind_retried_commands_runs_first_within_two_attempts(
    tmp_path: Path,
) -> None:
    ok, results = stop_first_figures(100, 0.25, tmp_path)
    assert all(r.retried_before_stop >= 2 for r in results), "want the motion command retried"
    assert ok >= 95, f"want STOP first within 2 attempts in >= 95 of 100 trials, got {ok}"
    assert sum(r.motion_executed_after for r in results) == 0, "STOP superseded the motion"


def test_a_thousand_replays_cost_the_robot_nothing_and_delay_nothing(tmp_path: Path) -> None:
    for seed in (1, 2):
        trial = replay_flood(seed, 1000, tmp_path)
        assert trial.replays_sent == 1000 and trial.stale_dropped == 1000, trial
        assert trial.robot_share_during_flood <= 0.10, trial
        assert trial.next_outcome == "executed" and trial.next_attempts <= 2, trial
        assert trial.executed == 2, "the flood executed nothing"
