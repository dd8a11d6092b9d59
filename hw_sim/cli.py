"""`zodiaq-sim`: run a scenario with the real daemon on the simulated robot; print its summary."""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
from pathlib import Path

from hw_sim.runner import DEFAULT_CONFIG, SimRunError, print_progress, run_scenario
from hw_sim.scenario import SEED_MAX, ScenarioError, load_scenario, shipped_scenarios
from zodiaq_fw.cli import OneLineParser, writable_dir_problem
from zodiaq_fw.errors import ZodiaqError


def _seed(text: str) -> int:
    try:
        seed = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"want a whole number, got {text!r}") from None
    if not 0 <= seed <= SEED_MAX:
        raise argparse.ArgumentTypeError(f"want 0..{SEED_MAX}, got {seed}")
    return seed


def _output_problem(args: argparse.Namespace) -> str | None:
    """Why the run's outputs could not be written, found before the run rather than after it."""
    if (problem := writable_dir_problem(args.log_dir)) is not None:
        return f"--log-dir {args.log_dir}: cannot write there: {problem}"
    summary: Path | None = args.summary
    if summary is None:
        return None
    if summary.is_dir():
        return f"--summary {summary}: is a directory"
    if (problem := writable_dir_problem(summary.parent)) is not None:
        return f"--summary {summary}: cannot write in {summary.parent}: {problem}"
    if summary.exists() and not os.access(summary, os.W_OK):
        return f"--summary {summary}: not writable"
    return None


def main(argv: list[str] | None = None) -> int:
    parser = OneLineParser(
        prog="zodiaq-sim",
        description="Fly the simulated ZodiAq through a scenario and print a JSON summary.",
    )
    parser.add_argument(
        "scenario",
        nargs="?",
        default="square",
        help=f"a YAML file or one of: {', '.join(shipped_scenarios())} (default: square)",
    )
    parser.add_argument(
        "--seed", type=_seed, help=f"random seed 0..{SEED_MAX} (default: the scenario's)"
    )
    parser.add_argument("--summary", type=Path, help="also write the summary JSON here")
    parser.add_argument(
        "--log-dir", type=Path, default=Path("runs"), help="where run logs go (default: runs/)"
    )
    parser.add_argument(
        "--config",
        type=Path,
        default=DEFAULT_CONFIG,
        help="firmware config (default: config/zodiaq.yaml)",
    )
    parser.add_argument("--realtime", action="store_true", help="run at wall-clock speed")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    try:
        scn = load_scenario(args.scenario, args.config)
        if (problem := _output_problem(args)) is not None:
            print(f"zodiaq-sim: error: {problem}", file=sys.stderr)
            return 2
        seed = scn.seed if args.seed is None else args.seed
        if not args.quiet:
            print(
                f"zodiaq-sim: {scn.name}, {scn.duration_s:.0f} s simulated, seed {seed}",
                file=sys.stderr,
            )
        summary = run_scenario(
            scn,
            seed=seed,
            log_dir=args.log_dir,
            config_path=args.config,
            realtime=args.realtime,
            progress=None if args.quiet else print_progress,
            handle_signals=True,
        )
    except (ScenarioError, ZodiaqError, SimRunError) as err:
        print(f"zodiaq-sim: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("zodiaq-sim: interrupted", file=sys.stderr)
        return 130
    text = json.dumps(summary)
    if args.summary is not None:
        args.summary.write_text(text + "\n")
    if not args.quiet:
        print(
            f"zodiaq-sim: log {summary['log']}; plot it with: zodiaq-fw plot {summary['log']}",
            file=sys.stderr,
        )
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
