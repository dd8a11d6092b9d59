"""The soak's safety checks on telemetry: each promise, kept and broken."""

from __future__ import annotations

from typing import Any

import numpy as np

from hw_sim.soak import MAX_DEPTH_OVERSHOOT_M, safety_violations
from zodiaq_fw.config import SafetyConfig

CFG = SafetyConfig()
TICK_S = 0.05


def log(n: int = 100, **columns: Any) -> dict[str, Any]:
    """n ticks holding at 1 m, with the columns given replaced."""
    base: dict[str, Any] = {
        "t_s": np.arange(n) * TICK_S,
        "mode": ["HOLD"] * n,
        "fs_action": ["NONE"] * n,
        "depth_m": np.full(n, 1.0),
        "true_depth_m": np.full(n, 1.0),
        **{f"thr_{m}": np.zeros(n) for m in range(1, 13)},
    }
    return base | columns


def test_a_quiet_run_keeps_every_promise() -> None:
    assert safety_violations(log(), CFG) == []


def test_open_loop_throttles_under_a_failsafe_that_needs_the_depth_loop() -> None:
    mode = ["DIRECT"] * 100
    assert safety_violations(log(mode=mode, fs_action=["NO_HEADING"] * 100), CFG) == []
    (found,) = safety_violations(log(mode=mode, fs_action=["NONE"] * 50 + ["ASCEND"] * 50), CFG)
    assert found.startswith("DIRECT at t=2.50 s (50 ticks)"), found


def test_motors_turning_under_motors_off() -> None:
    (found,) = safety_violations(log(fs_action=["MOTORS_OFF"] * 100, thr_3=np.full(100, 0.1)), CFG)
    assert "motors on under MOTORS_OFF" in found


def test_blind_thrust_is_bounded_per_loss_of_depth_not_per_run() -> None:
    blind_ticks = round(CFG.blind_ascent_s / TICK_S)
    n = 3 * blind_ticks
    no_depth = np.full(n, np.nan)
    two_losses = no_depth.copy()
    two_losses[blind_ticks + 5] = 1.0  # depth seen once in between: a new loss after it
    mode = ["BLIND"] * blind_ticks + ["HOLD"] * 10 + ["BLIND"] * blind_ticks
    mode += ["IDLE"] * (n - len(mode))
    assert safety_violations(log(n, mode=mode, depth_m=two_losses), CFG) == []
    (found,) = safety_violations(log(n, mode=mode, depth_m=no_depth), CFG)
    assert "s of BLIND in one loss of depth from t=0.00 s" in found, found


def test_deeper_than_the_max_depth_failsafe_allows() -> None:
    limit_m = CFG.max_depth_m + CFG.max_depth_margin_m + MAX_DEPTH_OVERSHOOT_M
    depth = np.full(100, limit_m)
    assert safety_violations(log(true_depth_m=depth), CFG) == []
    depth[60] += 0.01
    (found,) = safety_violations(log(true_depth_m=depth), CFG)
    assert found.startswith(f"deeper than {limit_m:.2f} m at t=3.00 s"), found
