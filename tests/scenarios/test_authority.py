"""Issue 10 item 5 in the simulator: depth and heading moves use what the motors can give.

Each scenario runs with `control.allocation` put into its `config:`. Figures come from the
plant's true state in the telemetry CSV (true_depth_m, true_heading_deg), counted from the
command's time in the scenario (the acoustic link's delay included; the log's clock is the
daemon's, whose first row is the scenario's 0 s), so each can be recomputed from the run's log:
`python -m tests.scenarios.test_authority` prints them for both allocators.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

import numpy as np
import pytest

from hw_sim.runner import run_scenario
from hw_sim.scenario import SHIPPED_CONFIG, parse_scenario
from tests.scenarios.runs import RUNS_DIR
from zodiaq_fw.config import load_yaml
from zodiaq_fw.logs import read_telemetry

SEEDS = (1, 2, 3, 4, 5)
SCENARIOS = Path(__file__).resolve().parents[2] / "hw_sim" / "scenarios"
DEPTH_BAND_M, HEADING_BAND_DEG = 0.02, 3.0


@cache
def run(name: str, seed: int, allocation: str) -> tuple[float, dict[str, np.ndarray]]:
    """The command's time (s, on the log's clock) and the telemetry of scenario `name` with the
    allocator chosen."""
    path = SCENARIOS / f"{name}.yaml"
    data = load_yaml(path.read_bytes(), str(path))
    data["name"] = f"{name}-{allocation}"
    data["config"] = {"control": {"allocation": allocation}}
    (move,) = [c for c in data["commands"] if c["cmd"] in ("depth", "rotate")]
    summary = run_scenario(
        parse_scenario(data, str(path), SHIPPED_CONFIG), seed=seed, log_dir=RUNS_DIR / "authority"
    )
    log = read_telemetry(summary["log"])
    return float(log["t_s"][0] + move["at_s"]), log


def settle_and_overshoot(
    t: np.ndarray, value: np.ndarray, start: float, target: float, band: float, from_s: float
) -> tuple[float, float]:
    """Time from from_s (s) until value stays within band of target, and how far it went past
    target (0 if never), in value's units."""
    after = t >= from_s
    t, value = t[after], value[after]
    outside = np.flatnonzero(np.abs(value - target) > band)
    settle = 0.0 if outside.size == 0 else float(t[min(outside[-1] + 1, t.size - 1)] - from_s)
    if outside.size and outside[-1] == t.size - 1:
        settle = float("inf")
    past = (value - target) * np.sign(target - start)
    return settle, float(max(0.0, past.max()))


def depth_figures(name: str, seed: int, allocation: str = "ft") -> tuple[float, float]:
    at_s, log = run(name, seed, allocation)
    t, depth = log["t_s"], log["true_depth_m"]
    target = float(log["depth_sp_m"][-1])
    start = float(depth[np.searchsorted(t, at_s)])
    return settle_and_overshoot(t, depth, start, target, DEPTH_BAND_M, at_s)


def turn_settle_s(seed: int, allocation: str) -> float:
    at_s, log = run("heading-step-180", seed, allocation)
    t, heading = log["t_s"], log["true_heading_deg"]
    start = float(heading[np.searchsorted(t, at_s)])
    # Heading relative to the start, unwrapped: the half turn runs from 0 to about 180 deg.
    turned = np.degrees(np.unwrap(np.radians(heading - start)))
    target = float((log["heading_sp_deg"][-1] - start) % 360.0)
    return settle_and_overshoot(t, np.abs(turned), 0.0, target, HEADING_BAND_DEG, at_s)[0]


_DEPTH_CASES = [
    (name, settle_max_s, seed)
    for name, settle_max_s in (("depth-change-1.4m", 42.0), ("depth-change-0.7m", 25.0))
    for seed in SEEDS
]


@pytest.mark.parametrize(("name", "settle_max_s", "seed"), _DEPTH_CASES)
def test_depth_change_uses_the_heave_limit_without_overshoot(
    name: str, settle_max_s: float, seed: int
) -> None:
    settle, overshoot = depth_figures(name, seed)
    assert settle <= settle_max_s, f"{name} seed {seed}: within 2 cm after {settle} s"
    assert overshoot <= DEPTH_BAND_M, f"{name} seed {seed}: overshoot {overshoot:.4f} m"


@pytest.mark.parametrize("seed", SEEDS)
def test_half_turn_settles_faster_than_with_the_pair_law(seed: int) -> None:
    ft, pairs = turn_settle_s(seed, "ft"), turn_settle_s(seed, "pairs")
    assert 1.5 * ft <= pairs, f"seed {seed}: ft {ft} s, pairs {pairs} s (want 1.5x faster)"


def figures(seeds: tuple[int, ...] = SEEDS) -> None:
    """The issue's figures for both allocators (not a test)."""
    for allocation in ("ft", "pairs"):
        for seed in seeds:
            parts = []
            for name in ("depth-change-1.4m", "depth-change-0.7m"):
                settle, overshoot = depth_figures(name, seed, allocation)
                parts.append(f"{name} {settle:.2f} s, overshoot {100 * overshoot:.2f} cm")
            parts.append(f"180 deg turn {turn_settle_s(seed, allocation):.2f} s")
            print(f"{allocation:<5} seed {seed}: " + "; ".join(parts))


if __name__ == "__main__":
    figures()
