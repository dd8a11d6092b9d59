"""Seeded trials of the acoustic link alone: the console's client against the robot's CommandLink.

    python -m hw_sim.link_trials [--trials 100] [--loss 0.25]

Both ends are the firmware's own code (tools/surface_client.SurfaceClient, command_link.
CommandLink) on the real Nanomodem driver over simulated modems in one simulated body of water;
the robot's `execute` records what it was told to do and when. Figures printed:
- stop-first: five motion commands are queued while the water is silent (their first one is
  retried), then STOP; in how many trials the robot executes STOP before any of them and within
  two of STOP's attempts.
- replay-flood: an attacker replays the robot's latest genuine frame 1,000 times back to back;
  the robot's share of the air time during the flood and how many attempts the operator's next
  command needs once it ends.
"""

from __future__ import annotations

import argparse
import asyncio
import random
import tempfile
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TypeVar

import numpy as np

from hw_sim.acoustic import AcousticChannel
from hw_sim.attacker import Attacker
from hw_sim.modem import SimNanomodem
from hw_sim.vtime import VirtualTimeLoop
from zodiaq_fw.command_link import CommandLink
from zodiaq_fw.drivers.nanomodem import Nanomodem
from zodiaq_fw.hal import InlineBusWorker
from zodiaq_fw.link import frames
from zodiaq_fw.link.commands import (
    AccelCommand,
    Command,
    DepthCommand,
    HeadingCommand,
    MotorsCommand,
    NakReason,
    RotateCommand,
    StopCommand,
)
from zodiaq_fw.link.delivery import Order
from zodiaq_fw.link.keyfile import SequenceStore
from zodiaq_fw.tools.surface_client import SurfaceClient

T = TypeVar("T")
KEY = bytes(range(32))
ROBOT, SURFACE, ATTACKER = 7, 1, 66
ROBOT_AT = np.array([20.0, 10.0, -2.0])
SURFACE_AT = np.array([0.0, 0.0, -0.2])
ATTACKER_AT = np.array([3.0, 2.0, -0.5])
STATUS = frames.Status(depth_m=1.0, heading_deg=0.0, mode=1, failsafes=0, supply_v=12.0)
MOTION: tuple[Command, ...] = (
    AccelCommand(0.006, 0.0),
    DepthCommand(1.5),
    HeadingCommand(90.0),
    RotateCommand(45.0),
    MotorsCommand.of({6: 0.3}),
)


@dataclass
class Water:
    """One simulated pool: the operator's client, the robot's link, an attacker."""

    loop: asyncio.AbstractEventLoop
    channel: AcousticChannel
    client: SurfaceClient
    link: CommandLink
    attacker: Attacker
    executed: list[tuple[float, Command]] = field(default_factory=list)  # (t, cmd)

    def executed_with_seqs(self) -> list[tuple[float, int, Command]]:
        """(t, seq, command) of each execution (the link logs the seq after execute returns)."""
        seqs = [seq for _, seq, _ in self.link.executed_log]
        return [(t, seq, cmd) for (t, cmd), seq in zip(self.executed, seqs, strict=True)]


def _run(main: Callable[[], Awaitable[T]]) -> T:
    loop = VirtualTimeLoop()
    try:
        return loop.run_until_complete(asyncio.wait_for(main(), timeout=7200.0))
    finally:
        loop.close()


async def _water(seed: int, loss: float, folder: Path) -> Water:
    loop = asyncio.get_running_loop()
    channel = AcousticChannel(
        np.random.default_rng([seed, 0x71]), loop.call_at, loop.time, loss=loss
    )
    robot_modem = Nanomodem(SimNanomodem(ROBOT, channel, lambda: ROBOT_AT, loop.time))
    surface_modem = Nanomodem(SimNanomodem(SURFACE, channel, lambda: SURFACE_AT, loop.time))
    executed: list[tuple[float, Command]] = []

    def execute(cmd: Command) -> NakReason | None:
        executed.append((loop.time(), cmd))
        return None

    link = CommandLink(
        robot_modem,
        KEY,
        ROBOT,
        SURFACE,
        SequenceStore(folder / f"robot-{seed}.seq"),
        execute,
        lambda: STATUS,
        InlineBusWorker().call,
    )
    client = SurfaceClient(
        surface_modem,
        ROBOT,
        KEY,
        SequenceStore(folder / f"surface-{seed}.seq"),
        rng=random.Random(seed),
    )
    attacker = Attacker(
        SimNanomodem(ATTACKER, channel, lambda: ATTACKER_AT, loop.time),
        channel,
        victim_address=ROBOT,
        listen_address=SURFACE,
        rng=np.random.default_rng([seed, 0xA77]),
    )
    await surface_modem.open()
    water = Water(loop, channel, client, link, attacker, executed)
    return water


@dataclass(frozen=True)
class StopTrial:
    retried_before_stop: int  # attempts the first motion command had made when STOP was typed
    stop_attempt: int | None  # STOP's attempt that the robot executed, if it executed it first
    stop_delay_s: float | None  # from STOP typed to the robot's first execution after it
    stop_outcome: str
    motion_executed_after: int  # motion commands the robot executed after STOP was typed


@dataclass(frozen=True)
class FloodTrial:
    first: str  # outcome of the command before the flood
    replays_sent: int
    robot_share_during_flood: float  # the robot's air time over all air time while flooded
    stale_dropped: int
    next_outcome: str
    next_attempts: int
    executed: int


def stop_first(seed: int, loss: float, folder: Path) -> StopTrial:
    """One trial: is STOP, queued behind five retried motion commands, executed first?"""

    async def main() -> StopTrial:
        w = await _water(seed, loss, folder)
        serve = asyncio.create_task(w.link.run())
        deliver = asyncio.create_task(w.client.run())
        t0 = w.loop.time()
        w.channel.add_silence(t0, 15.0)  # the water carries nothing: the first one is retried
        for cmd in MOTION:
            w.client.submit(cmd)
        await asyncio.sleep(15.0)
        stop_queued_s = w.loop.time()
        retried = w.client.dispatcher.orders[0].attempts
        stop = w.client.submit(StopCommand())
        await asyncio.sleep(60.0)
        deliver.cancel()
        serve.cancel()
        after = [(t, seq, c) for t, seq, c in w.executed_with_seqs() if t >= stop_queued_s]
        first = after[0] if after else None
        stop_attempt = None
        if first is not None and isinstance(first[2], StopCommand):
            stop_attempt = frames.split_seq(first[1])[1] // 2 + 1  # a pair per attempt
        return StopTrial(
            retried_before_stop=retried,
            stop_attempt=stop_attempt,
            stop_delay_s=None if first is None else round(first[0] - stop_queued_s, 2),
            stop_outcome=stop.outcome.value,
            motion_executed_after=sum(1 for _, _, c in after if not isinstance(c, StopCommand)),
        )

    return _run(main)


def replay_flood(seed: int, replays: int, folder: Path) -> FloodTrial:
    """One trial: the latest genuine frame replayed `replays` times, then the next command."""

    async def main() -> FloodTrial:
        w = await _water(seed, 0.0, folder)
        serve = asyncio.create_task(w.link.run())
        deliver = asyncio.create_task(w.client.run())
        first = await w.client.send(DepthCommand(1.2))
        robot_before = w.channel.stats.airtime_by_sender.get(ROBOT, 0.0)
        total_before = w.channel.stats.airtime_s
        await w.attacker.run("replay_last", replays)
        robot_air = w.channel.stats.airtime_by_sender.get(ROBOT, 0.0) - robot_before
        total_air = w.channel.stats.airtime_s - total_before
        nxt: Order = await w.client.send(HeadingCommand(45.0))
        deliver.cancel()
        serve.cancel()
        return FloodTrial(
            first=first.outcome.value,
            replays_sent=len(w.attacker.sent),
            robot_share_during_flood=round(robot_air / total_air, 4) if total_air else 0.0,
            stale_dropped=w.link.stats.stale,
            next_outcome=nxt.outcome.value,
            next_attempts=nxt.attempts,
            executed=len(w.executed),
        )

    return _run(main)


def stop_first_figures(trials: int, loss: float, folder: Path) -> tuple[int, list[StopTrial]]:
    """(trials where STOP ran first within 2 attempts, every trial) for seeds 1..trials."""
    results = [stop_first(seed, loss, folder) for seed in range(1, trials + 1)]
    ok = sum(1 for r in results if r.stop_attempt is not None and r.stop_attempt <= 2)
    return ok, results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=100)
    parser.add_argument("--loss", type=float, default=0.25)
    parser.add_argument("--replays", type=int, default=1000)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        ok, results = stop_first_figures(args.trials, args.loss, Path(tmp))
        delays = sorted(r.stop_delay_s for r in results if r.stop_delay_s is not None)
        retried = [r.retried_before_stop for r in results]
        print(
            f"stop-first, {args.loss:.0%} loss: STOP executed first within 2 attempts in "
            f"{ok}/{len(results)} trials; the first motion command had made "
            f"{min(retried)}..{max(retried)} attempts when STOP was typed; delay to execution "
            f"median {delays[len(delays) // 2]:.1f} s, max {delays[-1]:.1f} s; motion commands "
            f"executed after STOP: {sum(r.motion_executed_after for r in results)}"
        )
        for seed in (1, 2, 3):
            print(f"replay-flood seed {seed}: {replay_flood(seed, args.replays, Path(tmp))}")


if __name__ == "__main__":
    main()
