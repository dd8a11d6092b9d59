"""Soak: hours of random operator commands and random part faults on the simulated robot.

    python -m hw_sim.soak [--seeds 1 2 3] [--hours 2]
    python -m hw_sim.soak --idle [--hours 2]

Each seed builds a random scenario (commands every 20..120 s from the whole command set, a fault
on a random part every 1..6 min, from 0.2 s to 20 s long), runs it, and checks what the issue
asks of a long unattended run: the daemon never stops with an error (no exception escapes, no
task dies), the event loop reports no error, every failsafe of the summary is in events.jsonl,
the process's resident memory grows by less than 5 MB between 10 % and 100 % of the run, and
the telemetry CSV keeps the failsafes' promises (`safety_violations`). Prints one line per seed
and exits 1 if any check fails. A measurement, not a unit test.

--idle runs the `idle` scenario (nothing scripted, at 1 m) for --hours instead, and prints how
fast the process's resident memory grows while it runs: MB per simulated hour, below 2 to pass.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from hw_sim.faults import FAULT_KINDS
from hw_sim.runner import run_scenario
from hw_sim.scenario import SHIPPED_CONFIG, Scenario, load_scenario, parse_scenario
from hw_sim.world import FAULT_DEVICES
from zodiaq_fw.config import SafetyConfig, load_config
from zodiaq_fw.logs import read_telemetry

MEMORY_GROWTH_LIMIT_MB = 5.0
# How far past the max_depth failsafe's own depth the robot may go before its ascent turns it.
MAX_DEPTH_OVERSHOOT_M = 0.1
IDLE_GROWTH_LIMIT_MB_PER_H = 2.0
# Idle growth is taken between these tenths of the run, both while it runs: before the first,
# start-up fills buffers and caches; after the run, the summary copies the per-tick records.
_IDLE_FROM_TENTH, _IDLE_TO_TENTH = 2, 9
_PAGE_BYTES = 4096


def _rss_mb() -> float:
    """Resident set size of this process, MB (Linux /proc)."""
    pages = int(Path("/proc/self/statm").read_text().split()[1])
    return pages * _PAGE_BYTES / 1e6


def run_sampling_rss(scn: Scenario, log_dir: Path) -> tuple[dict[str, Any], dict[int, float]]:
    """Run scn; its summary, and this process's resident memory (MB) at each tenth of the run:
    1..9 while it runs, 10 once it has returned."""
    rss: dict[int, float] = {}

    def progress(done_s: float, total_s: float) -> None:
        rss[round(10 * done_s / total_s)] = _rss_mb()

    s = run_scenario(scn, log_dir=log_dir, progress=progress)
    rss[10] = _rss_mb()
    return s, rss


def idle_growth(hours: float, log_dir: Path) -> tuple[float, dict[str, Any]]:
    """The `idle` scenario run for `hours`: how fast this process's resident memory grows from
    20 % to 90 % of the run, MB per simulated hour; and the run's summary."""
    scn = dataclasses.replace(load_scenario("idle"), duration_s=hours * 3600.0)
    s, rss = run_sampling_rss(scn, log_dir)
    span_h = hours * (_IDLE_TO_TENTH - _IDLE_FROM_TENTH) / 10
    return (rss[_IDLE_TO_TENTH] - rss[_IDLE_FROM_TENTH]) / span_h, s


def random_command(rng: np.random.Generator, at_s: float) -> dict[str, Any]:
    """One operator command, mostly sensible, sometimes refused (that is part of the soak)."""
    pick = rng.integers(0, 14)
    c: dict[str, Any] = {"at_s": round(at_s, 1)}
    match int(pick):
        case 0:
            c |= {"cmd": "depth", "depth_m": round(float(rng.uniform(0.8, 2.2)), 2)}
        case 1:
            c |= {"cmd": "heading", "heading_deg": round(float(rng.uniform(0, 360)), 1)}
        case 2:
            c |= {"cmd": "rotate", "delta_deg": round(float(rng.uniform(-400, 400)), 1)}
        case 3:
            c |= {"cmd": "accel", "x_mps2": round(float(rng.uniform(-0.01, 0.01)), 4)}
            c |= {"y_mps2": round(float(rng.uniform(-0.01, 0.01)), 4)}
            if rng.random() < 0.5:
                c["duration_s"] = round(float(rng.uniform(5, 90)), 1)
        case 4:
            c |= {"cmd": "hold"}
        case 5:
            c |= {"cmd": "clear"}
        case 6:
            c |= {"cmd": "status"}
        case 7:
            c |= {"cmd": "mission", "mission": str(rng.choice(["square", "straight", "crawl"]))}
        case 8:
            c |= {"cmd": "mission_abort"}
        case 9:
            c |= {"cmd": "motors", "throttles": {6: -0.5, 8: -0.5, 10: 0.5, 12: 0.5}}
        case 10:
            c |= {"cmd": "stop"}
        case 11:
            c |= {"cmd": "surface"}
        case _:  # minutes of DIRECT pulses or a slow turn, cut short by what comes next
            c |= {"cmd": "calibrate", "what": str(rng.choice(["motors", "compass"]))}
    return c


def safety_violations(log: dict[str, Any], cfg: SafetyConfig) -> list[str]:
    """What the failsafes promise, checked on a run's telemetry (the CSV alone; true depth from
    the simulator's columns): no open-loop throttles under ASCEND or a stronger action, motors
    off under MOTORS_OFF, at most blind_ascent_s of BLIND thrust per loss of depth, and no
    deeper than the max_depth failsafe's depth plus MAX_DEPTH_OVERSHOOT_M."""
    t = log["t_s"]
    mode, action = np.asarray(log["mode"]), np.asarray(log["fs_action"])
    found = []

    def first(bad: np.ndarray, what: str) -> None:
        if bad.any():
            i = int(np.argmax(bad))
            found.append(f"{what} at t={t[i]:.2f} s ({int(bad.sum())} ticks)")

    first((mode == "DIRECT") & np.isin(action, ["ASCEND", "SURFACE", "MOTORS_OFF"]), "DIRECT")
    thr = np.column_stack([log[f"thr_{m}"] for m in range(1, 13)])
    first((action == "MOTORS_OFF") & np.any(thr != 0.0, axis=1), "motors on under MOTORS_OFF")
    tick_s = float(np.median(np.diff(t)))
    no_depth = ~np.isfinite(log["depth_m"])
    edges = np.flatnonzero(np.diff(np.r_[0, no_depth.astype(int), 0]))
    most_ticks = round(cfg.blind_ascent_s / tick_s) + 1  # in ticks: no rounding of a median
    for start, stop in zip(edges[::2], edges[1::2]):
        blind_ticks = int(np.sum(mode[start:stop] == "BLIND"))
        if blind_ticks > most_ticks:
            blind_s = blind_ticks * tick_s
            found.append(f"{blind_s:.1f} s of BLIND in one loss of depth from t={t[start]:.2f} s")
    limit_m = cfg.max_depth_m + cfg.max_depth_margin_m + MAX_DEPTH_OVERSHOOT_M
    first(log["true_depth_m"] > limit_m, f"deeper than {limit_m:.2f} m")
    return found


def random_scenario(seed: int, hours: float) -> dict[str, Any]:
    """A scenario mapping: random commands and faults over `hours`, errors never scored."""
    rng = np.random.default_rng([seed, 0x50AC])
    duration_s = hours * 3600.0
    commands = [{"at_s": 0, "cmd": "hold"}]
    t = float(rng.uniform(20, 120))
    while t < duration_s - 10.0:
        commands.append(random_command(rng, t))
        t += float(rng.uniform(20, 120))
    events = []
    t = float(rng.uniform(60, 360))
    while t < duration_s - 30.0:
        device = str(rng.choice(FAULT_DEVICES))
        kinds = [k for k in FAULT_KINDS if k != "hang"]  # a hang is the loop-stall scenario's
        events.append(
            {
                "at_s": round(t, 1),
                "fault": {
                    "device": device,
                    "kind": str(rng.choice(kinds)),
                    "duration_s": round(float(rng.choice([0.2, 1.0, 5.0, 20.0])), 1),
                },
            }
        )
        t += float(rng.uniform(60, 360))
    return {
        "name": f"soak-{seed}",
        "duration_s": duration_s,
        "seed": seed,
        "start": {"depth_m": 1.5, "heading_deg": float(rng.uniform(0, 360))},
        "commands": commands,
        "events": events,
        "score_from_s": duration_s,  # a soak scores nothing: it checks survival
    }


def soak(seed: int, hours: float, log_dir: Path) -> tuple[bool, str]:
    """Run one random soak; (passed, one line with its figures)."""
    data = random_scenario(seed, hours)
    scn = parse_scenario(data, f"soak seed {seed}")
    s, rss = run_sampling_rss(scn, log_dir)
    events = [json.loads(line) for line in (Path(s["log"]).parent / "events.jsonl").open()]
    logged = [e for e in events if e["kind"] == "failsafe"]
    growth_mb = rss[10] - rss.get(1, rss[10])
    problems = safety_violations(read_telemetry(s["log"]), load_config(SHIPPED_CONFIG).safety)
    if s["loop_errors"]:
        problems.append(f"event loop errors: {s['loop_errors'][:3]}")
    if len(logged) != len(s["failsafes"]):
        problems.append(f"{len(s['failsafes'])} failsafes, {len(logged)} in events.jsonl")
    if growth_mb >= MEMORY_GROWTH_LIMIT_MB:
        problems.append(f"memory grew {growth_mb:.1f} MB")
    faults = len(data["events"])
    kinds = sorted({f["kind"] for f in s["failsafes"]})
    line = (
        f"seed {seed}: {hours:g} h simulated in {s['wall_s']:.0f} s, {len(data['commands'])} "
        f"commands ({s['link']['acked']} answered), {faults} faults, {len(s['failsafes'])} "
        f"failsafes {kinds}, fault/recovered events {sum(e['kind'] == 'fault' for e in events)}/"
        f"{sum(e['kind'] == 'recovered' for e in events)}, memory growth {growth_mb:+.1f} MB"
        + (f"; FAILED: {'; '.join(problems)}" if problems else "; ok")
    )
    return not problems, line


def idle(hours: float, log_dir: Path) -> tuple[bool, str]:
    """Measure the idle scenario's memory growth; (passed, one line with its figures)."""
    growth_mb_per_h, s = idle_growth(hours, log_dir)
    passed = growth_mb_per_h < IDLE_GROWTH_LIMIT_MB_PER_H and not s["loop_errors"]
    line = (
        f"idle: {hours:g} h simulated in {s['wall_s']:.0f} s, memory growth "
        f"{growth_mb_per_h:+.3f} MB per simulated hour ({10 * _IDLE_FROM_TENTH}.."
        f"{10 * _IDLE_TO_TENTH} % of the run; limit {IDLE_GROWTH_LIMIT_MB_PER_H:g})"
        + (f"; event loop errors: {s['loop_errors'][:3]}" if s["loop_errors"] else "")
        + ("; ok" if passed else "; FAILED")
    )
    return passed, line


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    parser.add_argument("--hours", type=float, default=2.0)
    parser.add_argument(
        "--idle", action="store_true", help="the idle scenario's memory growth per simulated hour"
    )
    args = parser.parse_args()
    ok = True
    with tempfile.TemporaryDirectory() as tmp:
        if args.idle:
            passed, line = idle(args.hours, Path(tmp))
            print(line, flush=True)
            return 0 if passed else 1
        for seed in args.seeds:
            passed, line = soak(seed, args.hours, Path(tmp))
            print(line, flush=True)
            ok &= passed
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
