"""Commands over the simulated acoustic link: loss, corruption, an attacker, stored missions."""

from __future__ import annotations

from functools import cache
from pathlib import Path

import numpy as np
import pytest

from hw_sim.runner import run_scenario
from hw_sim.scenario import load_scenario
from tests.scenarios.runs import RUNS_DIR
from zodiaq_fw.logs import read_telemetry

SEEDS = (1, 2, 3, 4, 5)


@cache
def summary(name: str, seed: int) -> dict:
    return run_scenario(load_scenario(name), seed=seed, log_dir=RUNS_DIR)


def _operator_kept_command(link: dict) -> None:
    """Issue 7's bar: every command executed (or superseded), none twice, nothing forged."""
    outcomes = [(e["command"], e["outcome"]) for e in link["exchanges"]]
    assert all(o in ("executed", "superseded") for _, o in outcomes), outcomes
    for e in link["exchanges"]:
        want = 1 if e["outcome"] == "executed" else (0, 1)
        got = len(e["executed_ids"])
        assert got == want if isinstance(want, int) else got in want, e
    assert link["attacker_accepted"] == 0, link
    assert link["unknown"] == 0 and link["still_live"] == 0, link


@pytest.mark.parametrize("seed", SEEDS)
def test_lossy_link_every_command_executed_once(seed: int) -> None:
    s = summary("lossy-link", seed)
    link = s["link"]
    n = len(load_scenario("lossy-link").commands)
    assert link["sent"] == n, f"want {n} sent, got {link}"
    _operator_kept_command(link)
    # No attacker and no jam: nothing needs superseding, every command is carried out.
    assert [e["outcome"] for e in link["exchanges"]] == ["executed"] * n, link["exchanges"]
    # The square path's bars still hold over the lossy link.
    assert s["depth_err_max_m"] <= 0.01 and s["heading_err_max_deg"] <= 3.0, s
    assert s["max_throttle"] <= 0.8 + 1e-9


def test_lossy_link_really_loses_packets() -> None:
    retries = sum(summary("lossy-link", seed)["link"]["retries"] for seed in SEEDS)
    assert retries > 0, "20 % loss should have forced some retries over five seeds"


@pytest.mark.parametrize("seed", SEEDS)
def test_square_under_attack_on_a_bad_link(seed: int) -> None:
    s = summary("attack-square", seed)
    link = s["link"]
    assert link["attacker_sent"] >= 60, link
    _operator_kept_command(link)
    # The first command queued after the attacker went quiet is carried out by the robot within
    # 10 s (the console hears of it when a reply gets through).
    done_s = link["attacker_done_s"]
    after = [e for e in link["exchanges"] if e["sent_s"] >= done_s]
    assert after and after[0]["outcome"] == "executed", (done_s, after)
    assert after[0]["executed_at_s"] - after[0]["sent_s"] <= 10.0, after[0]
    assert s["depth_err_max_m"] <= 0.01 and s["heading_err_max_deg"] <= 3.0, s
    assert s["failsafes"] == [] and s["loop_errors"] == [], s


@pytest.mark.parametrize("seed", (1, 2))
def test_a_replayed_frame_costs_the_robot_no_air_time(seed: int) -> None:
    s = summary("replay-flood", seed)
    link = s["link"]
    assert link["attacker_sent"] == 1000 and link["stale"] >= 990, link
    # The robot answered none of the replays: all its air time is replies to the operator's
    # own transmissions, at most one per frame.
    assert link["answered_retries"] + link["executed"] <= link["transmissions"], link
    assert link["robot_airtime_share"] <= 0.10, link
    _operator_kept_command(link)
    last = link["exchanges"][-1]
    assert last["sent_s"] > link["attacker_done_s"], (last, link["attacker_done_s"])
    assert last["outcome"] == "executed" and last["attempts"] <= 2, last
    assert s["depth_err_max_m"] <= 0.01 and s["heading_err_max_deg"] <= 3.0, s


def test_attacker_gets_nothing_accepted() -> None:
    s = summary("attack", 1)
    link = s["link"]
    assert link["attacker_sent"] >= 2000, link
    assert link["attacker_accepted"] == 0, link
    # The attack reached the robot: most of its frames arrived intact (the rest collided with
    # the operator's retries through the jam) and were dropped silently, unanswered.
    # Seeds 1..3 drop 1,744..1,751 of 2,012 (86.7..87.0 %); the rest collided on the way.
    assert link["rejected"] + link["stale"] >= 0.85 * link["attacker_sent"], link
    assert link["answered_retries"] + link["executed"] <= link["transmissions"], link
    # Only the operator's commands were executed, each once; the robot kept holding until the
    # jamming cut it off from the operator for link_loss_s, then it surfaced.
    for e in link["exchanges"]:
        assert len(e["executed_ids"]) <= 1, e
    assert s["depth_err_max_m"] <= 0.01 and s["heading_err_max_deg"] <= 3.0, s
    fired = [(f["kind"], f["action"]) for f in s["failsafes"]]
    assert fired == [("link_loss", "SURFACE")], fired
    assert 600.0 <= s["failsafes"][0]["at_s"] <= 660.0, s["failsafes"]
    assert s["surfaced_at_s"] is not None, "want the jammed robot at the surface"
    # After the attack: the first frame is answered on its first attempt, clear gives the helm
    # back, and the operator's next command is carried out.
    after = [e for e in link["exchanges"] if e["sent_s"] > link["attacker_done_s"]]
    assert [(e["command"], e["outcome"]) for e in after] == [
        ("status", "executed"),
        ("clear", "executed"),
        ("depth", "executed"),
    ], after
    assert after[0]["attempts"] == 1, after


def test_descend_and_scan_mission() -> None:
    s = summary("descend-scan", 1)
    log = read_telemetry(s["log"])
    depth, heading, t = log["true_depth_m"], log["true_heading_deg"], log["t_s"]
    assert np.max(depth) == pytest.approx(2.0, abs=0.02), "want it down to the 2.0 m floor"
    # The turn comes once the floor is reached (a robot that descends faster turns sooner).
    floor_s = t[np.argmax(depth >= 1.98)]
    turned = np.degrees(np.unwrap(np.radians(heading[t >= floor_s])))
    assert turned[-1] - turned[0] == pytest.approx(360.0, abs=5.0), "want one full turn"


def test_refused_commands_get_a_nak_saying_why_and_change_nothing(tmp_path: Path) -> None:
    scn = tmp_path / "refusals.yaml"
    scn.write_text(
        """
name: refusals
duration_s: 40
start: {depth_m: 1.0, heading_deg: 0}
commands:
  - {at_s: 0, cmd: hold}
  - {at_s: 3, cmd: depth, depth_m: 9.0, beyond_limits: true}
  - {at_s: 6, cmd: zero_depth}
  - {at_s: 9, cmd: motors, throttles: {6: 0.95}, beyond_limits: true}
  - {at_s: 12, cmd: status}
score_from_s: 0
"""
    )
    s = run_scenario(load_scenario(str(scn)), log_dir=tmp_path)
    replies = [(e["outcome"], e["reply"]) for e in s["link"]["exchanges"]]
    assert replies == [
        ("executed", "ACK"),
        ("refused", "NAK OUT_OF_RANGE"),
        ("refused", "NAK NOT_AT_SURFACE"),
        ("refused", "NAK OUT_OF_RANGE"),
        ("executed", "ACK"),
    ], replies
    log = read_telemetry(s["log"])
    assert set(log["mode"][-100:]) == {"HOLD"}, "the refused MOTORS command did not leave HOLD"
    assert np.nanmax(log["depth_sp_m"]) < 1.05, "the refused depth did not become a setpoint"
    assert s["depth_err_max_m"] <= 0.01


def _mission_scenario(tmp_path: Path, mission: str, duration_s: float) -> Path:
    path = tmp_path / f"{mission}.yaml"
    path.write_text(
        f"""
name: mission-{mission}
duration_s: {duration_s}
start: {{depth_m: 1.0, heading_deg: 0}}
commands:
  - {{at_s: 0, cmd: mission, mission: {mission}}}
"""
    )
    return path


def test_square_mission_swims_the_square_holding_depth_and_heading(tmp_path: Path) -> None:
    s = run_scenario(
        load_scenario(str(_mission_scenario(tmp_path, "square", 180))), log_dir=tmp_path
    )
    log = read_telemetry(s["log"])
    extent = [np.ptp(log["true_x_m"]), np.ptp(log["true_y_m"])]
    assert min(extent) >= 1.0, f"want a square over 1 m a side, got {extent}"
    assert s["depth_err_max_m"] <= 0.01 and s["heading_err_max_deg"] <= 3.0, s


def test_crawl_mission_runs_the_papers_gait(tmp_path: Path) -> None:
    s = run_scenario(load_scenario(str(_mission_scenario(tmp_path, "crawl", 15))), log_dir=tmp_path)
    log = read_telemetry(s["log"])
    assert log["mode"][-1] == "DIRECT"
    last = {m: float(log[f"thr_{m}"][-1]) for m in range(1, 13)}
    want = {m: 0.0 for m in range(1, 13)} | {6: -0.5, 8: -0.5, 10: 0.5, 12: 0.5}
    assert last == pytest.approx(want, abs=1e-3), last
