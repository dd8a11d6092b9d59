"""Benchmark: every shipped scenario for seeds 1..5, with the figures the issues' bars name.

    python -m hw_sim.benchmark [--seeds 1 2 3 4 5] [--scenarios square straight ...] [--quick]
                               [--camera]

One line per run: the scenario's figures, the realtime factor, the firmware's microseconds per
control tick with the simulator's own time taken out, thread hops per tick (calls through the
platform's bus worker: round trips to the bus thread on the robot) and, when the summary has them,
the bus figures. hw_sim/tick_meter.py says what the firmware time does and does not hold; the
realtime factor is the metered run's (the meter's wrappers cost it a few per cent). A thread hop
is costed apart: one round trip through the robot's own bus worker thread, measured here.

--camera: the camera's cost instead. square-camera (the square path, recording all the way) as
shipped and with world.camera false (the same link traffic, the commands then refused): median
firmware us/tick and realtime factor of --median-runs runs each, and whether the control figures
are the same.

Then the firmware time of `square` as the median of --median-runs runs of one seed (the figure
the issue's bar names), which also checks that repeated runs give the same summary (wall time
aside), and the lowest realtime factor seen. Run logs go to a RAM disk where there is one
(/dev/shm), so the figures are the code's, not this machine's disk (on the robot the SD card's
fsync once a second comes on top). Timing is a measurement, not a test: it lives here, not in the
test suite; the machine's other load moves it, so compare figures taken in one run.
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import json
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

from hw_sim.runner import run_scenario
from hw_sim.scenario import Scenario, load_scenario, shipped_scenarios
from hw_sim.tick_meter import TickMeter
from zodiaq_fw.hal import ThreadBusWorker

_WALL_KEYS = ("wall_s", "realtime_factor", "log")
_RAM_DISK = Path("/dev/shm")
MEDIAN_SCENARIO = "square"
CAMERA_SCENARIO = "square-camera"
# The timed bus's figures (hw_sim/bus_worker.py), when the summary has them.
_BUS_KEYS = ("i2c_busy_pct", "i2c_by_device", "tick_late_pct")


def _bus_figures(s: dict[str, Any]) -> str:
    """The bus figures the summary holds, as `name value` pairs (per device: its busy %)."""
    parts = []
    for key in _BUS_KEYS:
        value = s.get(key)
        if isinstance(value, dict):
            value = ",".join(f"{k}={v['busy_pct']}" for k, v in value.items())
        if value is not None:
            parts.append(f"{key} {value}")
    return "  ".join(parts)


def _line(s: dict[str, Any], meter: TickMeter) -> str:
    def f(key: str, digits: int) -> str:
        value = s.get(key)
        return "-" if value is None else f"{value:.{digits}f}"

    steps = "; ".join(
        f"{st['kind']} settle {st['settle_s']} s, overshoot {st['overshoot']}, "
        f"travelled {st['travelled']}"
        for st in s["steps"]
    )
    rec = "; ".join(
        f"push back in {r['recovered_s']} s (max {r['max_excursion_m']} m)" for r in s["recoveries"]
    )
    fs = " ".join(f"{f['kind']}->{f['action']}@{f['at_s']}s" for f in s["failsafes"])
    if fs or s["surfaced_at_s"] is not None:
        rec += f" failsafes [{fs}] surfaced {s['surfaced_at_s']}"
    bus = _bus_figures(s)
    return (
        f"{s['scenario']:<26} seed {s['seed']}  x{s['realtime_factor']:<6} "
        f"fw {meter.firmware_us_per_tick:.0f} us/tick  hops {meter.hops_per_tick:.2f}/tick  "
        f"depth max {f('depth_err_max_m', 4)} m  heading max {f('heading_err_max_deg', 2)} deg  "
        f"thr {s['max_throttle']:.3f}  speed {f('mean_speed_mps', 4)}  "
        f"i2c {s['i2c_bytes_per_tick']} B/tick{'  ' + bus if bus else ''}  {steps} {rec}"
    )


def hop_cost_us(calls: int = 5000) -> float:
    """The event loop's CPU (us) for one round trip through the robot's bus worker thread
    (zodiaq_fw/hal.py ThreadBusWorker) with an empty job: what each thread hop adds on top of
    the firmware's figure, here (the loop thread's own CPU time, so other load moves it little)."""

    async def trips(worker: ThreadBusWorker) -> float:
        start = time.thread_time()
        for _ in range(calls):
            await worker.call(int)
        return (time.thread_time() - start) / calls

    worker = ThreadBusWorker("bench-hop")
    try:
        return 1e6 * asyncio.run(trips(worker))
    finally:
        worker.close()


def _run(scn: Scenario, seed: int, log_dir: Path) -> tuple[dict[str, Any], TickMeter]:
    meter = TickMeter()
    return run_scenario(scn, seed=seed, log_dir=log_dir, meter=meter), meter


def _log_dir() -> tempfile.TemporaryDirectory[str]:
    return tempfile.TemporaryDirectory(dir=_RAM_DISK if _RAM_DISK.is_dir() else None)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    # idle is an hour of nothing, for an operator at the console: not a benchmark.
    default = [name for name in shipped_scenarios() if name != "idle"]
    parser.add_argument("--scenarios", nargs="+", default=default)
    parser.add_argument(
        "--median-runs", type=int, default=5, help=f"runs of {MEDIAN_SCENARIO} for the median"
    )
    parser.add_argument(
        "--quick", action="store_true", help=f"only {MEDIAN_SCENARIO}, seed 1, and the median"
    )
    parser.add_argument(
        "--camera", action="store_true", help="the camera's cost: square-camera with and without"
    )
    args = parser.parse_args()
    if args.camera:
        camera_cost(args.median_runs)
        return
    if args.median_runs < 2:
        parser.error("--median-runs must be 2 or more (the runs also check determinism)")
    if args.quick:
        args.scenarios, args.seeds = [MEDIAN_SCENARIO], [1]
    factors: list[tuple[float, str]] = []
    with _log_dir() as tmp:
        for name in args.scenarios:
            scn = load_scenario(name)
            for seed in args.seeds:
                s, meter = _run(scn, seed, Path(tmp))
                factors.append((s["realtime_factor"], f"{name} seed {seed}"))
                print(_line(s, meter), flush=True)
        scn = load_scenario(MEDIAN_SCENARIO)
        runs = [_run(scn, args.seeds[0], Path(tmp)) for _ in range(args.median_runs)]
    figures = [meter.firmware_us_per_tick for _, meter in runs]
    hops = runs[0][1].hops_per_tick
    hop_us = hop_cost_us()
    median = statistics.median(figures)
    print(
        f"firmware {MEDIAN_SCENARIO} seed {args.seeds[0]}: "
        f"{median:.0f} us/tick, median of {len(figures)} runs "
        f"({' '.join(f'{x:.0f}' for x in figures)}); hops {hops:.2f}/tick"
    )
    print(
        f"thread hop on the robot's bus worker: {hop_us:.0f} us of the loop's CPU each here; "
        f"firmware with its hops: {median + hops * hop_us:.0f} us/tick"
    )
    file_us = 1e6 * runs[0][1].file_s / max(runs[0][1].ticks, 1)
    print(f"file thread (log flushes, state files; off the loop): {file_us:.1f} us/tick")
    if factors:
        lowest, where = min(factors)
        print(f"lowest realtime factor: x{lowest} ({where})")
    first = runs[0][0]
    same = all(first[k] == s[k] for s, _ in runs[1:] for k in first if k not in _WALL_KEYS)
    print(
        f"determinism ({MEDIAN_SCENARIO}, seed {args.seeds[0]}, {len(runs)} runs): "
        f"{'identical' if same else 'DIFFERENT'}"
    )
    if not same:
        print(*(json.dumps(s) for s, _ in runs), sep="\n")


_CONTROL_KEYS = (
    "depth_err_max_m",
    "depth_err_rms_m",
    "heading_err_max_deg",
    "heading_err_rms_deg",
    "max_throttle",
    "displacement_m",
    "mean_speed_mps",
    "tick_late_pct",
)


def camera_cost(runs: int) -> None:
    """The camera's cost to the tick and the realtime factor, and its effect on control."""
    scn = load_scenario(CAMERA_SCENARIO)
    variants = {
        "camera recording": scn,
        "no camera": dataclasses.replace(scn, world=dataclasses.replace(scn.world, camera=False)),
    }
    figures: dict[str, dict[str, Any]] = {}
    with _log_dir() as tmp:
        for name, variant in variants.items():
            done = [_run(variant, 1, Path(tmp)) for _ in range(runs)]
            us = [meter.firmware_us_per_tick for _, meter in done]
            rtf = [s["realtime_factor"] for s, _ in done]
            s = done[0][0]
            figures[name] = {k: s[k] for k in _CONTROL_KEYS}
            print(
                f"{CAMERA_SCENARIO} {name}: firmware {statistics.median(us):.0f} us/tick "
                f"({' '.join(f'{x:.0f}' for x in us)}), realtime factor "
                f"x{statistics.median(rtf)} ({' '.join(str(x) for x in rtf)}), "
                f"frames {s['camera']['frames']}",
                flush=True,
            )
    same = figures["camera recording"] == figures["no camera"]
    print(f"control figures with and without the camera: {'identical' if same else 'DIFFERENT'}")
    if not same:
        print(json.dumps(figures))


if __name__ == "__main__":
    main()
