"""Run one scenario: the real daemon on the simulated robot, in simulated (or wall-clock) time.

The daemon is the same object `zodiaq-fw run` starts on the robot; only its Platform differs: the
simulated I2C bus, the timed bus worker (bus_worker.py), and the plant's truth for the log.
Commands go straight into the daemon's intake queue at their scenario times.
"""

from __future__ import annotations

import asyncio
import dataclasses
import gc
import logging
import math
import os
import random
import shutil
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hw_sim.acoustic import AcousticChannel
from hw_sim.attacker import Attacker
from hw_sim.bus_worker import SimBusWorker
from hw_sim.camera import HULL_RADIUS_M, Mounting, Pool, SimCamera, SimDisk
from hw_sim.i2c_bus import BusTiming
from hw_sim.modem import SimNanomodem
from hw_sim.plant import FACE_NORMALS_B, G_MPS2, PlantParams
from hw_sim.pty_bridge import PtyBridge, open_pty_modem
from hw_sim.scenario import SHIPPED_CONFIG, Scenario, TimedAttack, TimedCommand, WorldParams
from hw_sim.summary import Records, camera_summary, summarize
from hw_sim.tick_meter import TickMeter
from hw_sim.vtime import VirtualTimeLoop, WallClockSleepError, vendor_sleeps_on
from hw_sim.world import TRUTH_COLUMNS, SimWorld
from zodiaq_fw.brake import stop_hats
from zodiaq_fw.config import CameraConfig, Config, load_config
from zodiaq_fw.daemon import DIVE_MARKER, Daemon
from zodiaq_fw.drivers.nanomodem import Nanomodem
from zodiaq_fw.hal import Platform
from zodiaq_fw.link.delivery import Order, Outcome
from zodiaq_fw.link.frames import Report, Status
from zodiaq_fw.link.keyfile import SequenceStore
from zodiaq_fw.tools.surface_client import SurfaceClient

log = logging.getLogger(__name__)

DEFAULT_CONFIG = SHIPPED_CONFIG
Progress = Callable[[float, float], None]


class SimRunError(RuntimeError):
    """The daemon stopped with an error during a simulated run (message: its reason)."""


def sim_config(cfg: Config, state_dir: Path, media_dir: Path | None = None) -> Config:
    """The robot's config with this run's files: link key and sequences, the saved depth zero,
    the compass and motor calibrations, and (given media_dir) the camera's footage."""
    depth = dataclasses.replace(cfg.sensors.depth, zero_file=str(state_dir / "surface_pressure"))
    imu = dataclasses.replace(cfg.sensors.imu, compass_file=str(state_dir / "compass.json"))
    link = dataclasses.replace(
        cfg.link,
        key_file=str(state_dir / "link.key"),
        sequence_file=str(state_dir / "robot.seq"),
    )
    camera = cfg.camera
    if media_dir is not None:
        camera = dataclasses.replace(camera, media_dir=str(media_dir))
    motors = dataclasses.replace(cfg.motors, calibration_file=str(state_dir / "motors.json"))
    return dataclasses.replace(
        cfg,
        sensors=dataclasses.replace(cfg.sensors, depth=depth, imu=imu),
        link=link,
        camera=camera,
        motors=motors,
    )


# The simulated wall clock: Unix time at the run's loop time 0 (2026-06-01 10:00 UTC), so the
# ages the firmware keeps across restarts (the depth zero) are the same in every run.
SIM_EPOCH_UNIX_S = 1_780_308_000.0
# On deck the daemon must be ready (its depth zero taken) within this long, s.
DECK_TIMEOUT_S = 30.0
# systemd's RestartSec: a killed daemon starts again this long after (s).
RESTART_S = 2.0


def make_state_files(state_dir: Path, seed: int) -> bytes:
    """This run's robot state as after preparing a dive; returns the pre-shared key.

    A fresh key (mode 0600, deterministic for the seed), no sequence numbers used yet, no depth
    zero (the daemon takes its own on deck: _zero_on_deck), no compass or motor calibration
    (each run's robot is its own), no motors declared failed before, no dive in progress.
    """
    state_dir.mkdir(parents=True, exist_ok=True)
    stale_files = ("surface_pressure", "compass.json", "motors.json", "failed_motors")
    for stale in (*state_dir.glob("*.seq"), *(state_dir / name for name in stale_files)):
        stale.unlink(missing_ok=True)
    (state_dir / DIVE_MARKER).unlink(missing_ok=True)
    key = np.random.default_rng([seed, 0x5EC]).integers(0, 256, 32, dtype=np.uint8).tobytes()
    path = state_dir / "link.key"
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as file:
        file.write(key.hex() + "\n")
    os.chmod(path, 0o600)
    return key


class _Recorder:
    """Collects per-tick columns (mission time) and what the PCA9685 registers hold.

    Columns are preallocated arrays (grown by doubling), so a long run's memory stays flat. For
    each signal sent, it notes how long after it every motor first read stopped at the chips
    (register changes between ticks and while no daemon runs included).
    """

    def __init__(self, world: SimWorld, expected_ticks: int) -> None:
        self.world = world
        self.origin_s = math.nan
        self.ticks = 0
        self._columns = {
            name: np.full(max(expected_ticks, 16), np.nan) for name in Records.__dataclass_fields__
        }
        self.stops: list[dict[str, Any]] = []  # {"t_s" (loop time), "motors_zero_after_s"}
        for hat in world.hats:
            hat.add_listener(self._on_motor_change)

    def _max_decoded(self) -> float:
        return max((abs(t) for t in self.world.decoded_throttles() if t is not None), default=0.0)

    def signal_sent(self, t_s: float) -> dict[str, Any]:
        """Start timing the motors' stop after a signal at t_s (loop time)."""
        stop: dict[str, Any] = {"t_s": t_s, "motors_zero_after_s": None}
        if self._max_decoded() == 0.0:
            stop["motors_zero_after_s"] = 0.0
        self.stops.append(stop)
        return stop

    def _on_motor_change(self, _motor: int, _throttle: float | None) -> None:
        waiting = [s for s in self.stops if s["motors_zero_after_s"] is None]
        if waiting and self._max_decoded() == 0.0:
            now_s = self.world.now_s()
            for stop in waiting:
                stop["motors_zero_after_s"] = round(now_s - stop["t_s"], 4)

    def __call__(self, row: Mapping[str, Any]) -> None:
        if math.isnan(self.origin_s):
            return
        if self.ticks == len(self._columns["t_s"]):
            for name, values in self._columns.items():
                self._columns[name] = np.concatenate((values, np.full(len(values), np.nan)))
        i, columns = self.ticks, self._columns
        columns["t_s"][i] = row["t_s"] - self.origin_s
        for name in _ROW_COLUMNS:
            value = row[name]
            columns[name][i] = math.nan if value is None else float(value)
        columns["max_decoded_throttle"][i] = self._max_decoded()
        self.ticks += 1

    def records(self) -> Records:
        n = self.ticks
        return Records(**{name: values[:n].copy() for name, values in self._columns.items()})


# Record columns copied from the daemon's telemetry row (setpoints, and the plant's truth).
_ROW_COLUMNS = tuple(
    name for name in Records.__dataclass_fields__ if name not in ("t_s", "max_decoded_throttle")
)


# Where the surface station's transducer hangs (world ENU, m): beside the pool's origin.
SURFACE_STATION_M = np.array([0.0, 0.0, -0.2])
ATTACKER_M = np.array([3.0, 2.0, -0.5])
ATTACKER_ADDRESS = 66


@dataclass
class SurfaceStation:
    """The operator's side: a modem at the surface, the console's client, and any attacker."""

    modem: SimNanomodem
    client: SurfaceClient
    attacker: Attacker
    orders: list[tuple[TimedCommand, Order]] = field(default_factory=list)
    scheduled: int = 0

    async def operate(self, commands: tuple[TimedCommand, ...], origin_s: float) -> None:
        """Queue each command at its time, as an operator typing at the console would."""
        loop = asyncio.get_running_loop()
        self.scheduled = len(commands)
        await self.client.modem.open()
        delivery = asyncio.create_task(self.client.run())
        try:
            for c in commands:
                await asyncio.sleep(max(0.0, origin_s + c.at_s - loop.time()))
                self.orders.append((c, self.client.submit(c.command, broadcast=c.broadcast)))
            await delivery
        finally:
            delivery.cancel()


def _surface_station(
    world: SimWorld,
    cfg: Config,
    key: bytes,
    state_dir: Path,
    loop: asyncio.AbstractEventLoop,
    seed: int,
    retries: int,
    range_m: float | None,
) -> SurfaceStation:
    modem = SimNanomodem(
        cfg.link.surface_address, world.channel, lambda: SURFACE_STATION_M, loop.time
    )
    client = SurfaceClient(
        Nanomodem(modem),
        cfg.link.address,
        key,
        SequenceStore(state_dir / "surface.seq"),
        retries=retries,
        rng=random.Random(seed),
        acoustic_range_m=range_m,
    )
    attacker_modem = SimNanomodem(ATTACKER_ADDRESS, world.channel, lambda: ATTACKER_M, loop.time)
    attacker = Attacker(
        attacker_modem,
        world.channel,
        victim_address=cfg.link.address,
        listen_address=cfg.link.surface_address,
        rng=np.random.default_rng([seed, 0xA77]),
    )
    return SurfaceStation(modem, client, attacker)


def _open_console(station: SurfaceStation, daemon: Daemon, channel: AcousticChannel) -> PtyBridge:
    """A second surface modem on a pty, for `zodiaq-fw surface` (wall-clock runs only).

    It shares the scripted operator's address and sequence file, so both can command the robot;
    two stations transmitting at once collide like any two modems (each then retries after a
    random pause), so a console is best used with a scenario that scripts nothing (idle).
    """
    loop = asyncio.get_running_loop()
    modem = SimNanomodem(station.modem.address, channel, lambda: SURFACE_STATION_M, loop.time)
    bridge = open_pty_modem(modem, loop)
    link = daemon.cfg.link
    seq_file = Path(link.key_file).with_name("surface.seq")
    print(
        f"zodiaq-sim: surface modem on {bridge.path}; command the robot with:\n"
        f"  zodiaq-fw surface --port {bridge.path} --robot {link.address} --key {link.key_file} "
        f"--seq-file {seq_file}",
        file=sys.stderr,
        flush=True,
    )
    return bridge


@dataclass
class _Run:
    """The daemons of one scenario run: the first, and one more after every KILL."""

    daemons: list[Daemon]
    make: Callable[[int], Daemon]  # a fresh daemon for the n-th restart
    recorder: _Recorder
    bus_worker: SimBusWorker  # the platform's (a meter may wrap it): its jobs are thread hops
    disk: SimDisk  # the free disk the camera sees
    signals: list[tuple[str, dict[str, Any]]] = field(default_factory=list)  # (name, stop timing)

    @property
    def current(self) -> Daemon:
        return self.daemons[-1]

    def signal(self, name: str, now_s: float) -> None:
        """Deliver a signal as the daemon's handlers (or the kernel, for KILL) would."""
        self.signals.append((name, self.recorder.signal_sent(now_s)))
        if name == "KILL":
            self.current.kill()
        else:
            self.current.request_stop(f"SIG{name}")


def _brake_first(daemon: Daemon) -> None:
    """What `zodiaq-fw run` does before anything else (zodiaq_fw/brake.py): every output of each
    HAT in daemon's config off, through its platform's bus."""
    hats = sorted({w.hat_address for w in daemon.cfg.motors.wiring})
    platform = daemon.platform
    for problem in stop_hats(platform.i2c, hats, platform.bus_name)[1]:
        log.warning("brake: %s", problem)


def sim_camera(
    cam: CameraConfig, world: SimWorld, params: WorldParams, loop: asyncio.AbstractEventLoop
) -> SimCamera:
    """The simulated camera with the firmware config's mounting, on the plant's true pose."""
    mount = Mounting(
        normal_b=FACE_NORMALS_B[cam.face - 1],
        roll_deg=cam.roll_deg,
        offset_m=cam.offset_m,
        hfov_deg=cam.hfov_deg,
        width=cam.resolution[0],
        height=cam.resolution[1],
    )
    pool = Pool(
        floor_depth_m=world.plant.params.floor_depth_m + HULL_RADIUS_M,
        half_size_m=params.pool_half_m,
        coral=params.coral,
    )

    def pose() -> tuple[float, np.ndarray, np.ndarray]:
        plant = world.plant
        return plant.t_s, plant.position_m, plant.R_bw

    return SimCamera(mount, pool, pose, loop.time, params.camera_fps)


def _platform(
    world: SimWorld,
    modem_port: Any,
    loop: asyncio.AbstractEventLoop,
    disk: SimDisk,
    camera: SimCamera | None = None,
) -> Platform:
    """The simulated robot's platform; without a camera, as a robot without picamera2.

    The camera's frames ride on the truth column, read once per control tick (the physics just
    stepped to the tick): no timer of their own (hw_sim/camera.py says why)."""

    def truth() -> Mapping[str, float]:
        row = world.truth()
        if camera is not None:
            camera.catch_up()
        return row

    return Platform(
        i2c=world.bus,
        bus_name=world.bus.name,
        worker=SimBusWorker(world.bus),
        modem_port=modem_port,
        truth=truth,
        truth_columns=TRUTH_COLUMNS,
        wall_time=lambda: SIM_EPOCH_UNIX_S + loop.time(),
        camera=camera,
        camera_absent="no camera (scenario world.camera: false)",
        disk_free=disk.free_bytes,
    )


async def _zero_on_deck(world: SimWorld, daemon: Daemon) -> None:
    """The daemon starts on deck, zeroes its depth sensor on the air, then is stopped.

    As an operator prepares a dive: the robot is switched on out of the water and zeroes there
    (the day's air pressure, as its own sensor reads it: offset, noise and all); the mission's
    daemon then starts in the water and keeps that zero (control/depth_zero.py).
    """
    world.on_deck = True
    try:
        task = asyncio.create_task(daemon.run(install_signal_handlers=False))
        ready = asyncio.create_task(daemon.ready.wait())
        await asyncio.wait([task, ready], timeout=DECK_TIMEOUT_S, return_when="FIRST_COMPLETED")
        ready.cancel()
        daemon.request_stop("on deck: zeroed, going in")
        await task
    finally:
        world.on_deck = False


def _inject(world: SimWorld, scn: Scenario, origin_s: float, run: _Run) -> None:
    """Schedule the scenario's pushes, faults, leaks, heat, silences and signals."""
    loop = asyncio.get_running_loop()
    for e in scn.events:
        if e.force_n != (0.0, 0.0, 0.0):
            world.plant.add_force(e.force_n, origin_s + e.at_s, e.duration_s)
        else:
            world.plant.add_torque(e.torque_nm, origin_s + e.at_s, e.duration_s)
    for f in scn.faults:
        world.inject_fault(f.device, f.kind, origin_s + f.at_s, f.duration_s)
    for leak in scn.leaks:
        world.plant.add_leak(leak.rh_pct_per_min, origin_s + leak.at_s)
    for heat in scn.heats:
        world.plant.add_heat(heat.c_per_min, origin_s + heat.at_s)
    for quiet in scn.silences:
        world.channel.add_silence(origin_s + quiet.at_s, quiet.duration_s)
    for change in scn.disks:
        loop.call_at(origin_s + change.at_s, run.disk.set_free_mb, change.free_mb)

    def deliver(name: str) -> None:
        run.signal(name, loop.time())

    for sig in scn.signals:
        loop.call_at(origin_s + sig.at_s, deliver, sig.signal)


async def _mission(
    run: _Run,
    world: SimWorld,
    station: SurfaceStation,
    scn: Scenario,
    recorder: _Recorder,
    progress: Progress | None,
    realtime: bool,
    handle_signals: bool,
) -> int:
    loop = asyncio.get_running_loop()
    daemon = run.current
    task = asyncio.create_task(daemon.run(install_signal_handlers=handle_signals))
    ready = asyncio.create_task(daemon.ready.wait())
    await asyncio.wait([task, ready], return_when=asyncio.FIRST_COMPLETED)
    if not daemon.ready.is_set():
        ready.cancel()
        return await task
    origin = loop.time()
    recorder.origin_s = origin
    world.reset_bus_stats()  # bus figures are the mission's, not the start-up's
    run.bus_worker.calls = 0
    console = _open_console(station, daemon, world.channel) if realtime else None
    background = [asyncio.create_task(station.operate(scn.commands, origin))]

    def start_attack(attack: TimedAttack) -> None:
        background.append(asyncio.create_task(station.attacker.run(attack.attack, attack.count)))

    for a in scn.attacks:
        loop.call_at(origin + a.at_s, start_attack, a)
    _inject(world, scn, origin, run)
    if progress is not None:
        for k in range(1, 10):
            loop.call_at(
                origin + scn.duration_s * k / 10, progress, scn.duration_s * k / 10, scn.duration_s
            )
    end_s = origin + scn.duration_s
    loop.call_at(end_s, lambda: run.current.request_stop("end of scenario"))
    try:
        code = await task
        # A killed daemon, or one that failed (exit code 1: a crash, a start that failed), is
        # started again by systemd (Restart=always, RestartSec; RestartPreventExitStatus=2).
        while (run.current.killed or code == 1) and loop.time() < end_s:
            await asyncio.sleep(min(RESTART_S, end_s - loop.time()))
            if loop.time() >= end_s:
                break
            _brake_first(run.current)  # the new process brakes before it builds any driver
            run.daemons.append(run.make(len(run.daemons)))
            code = await run.current.run(install_signal_handlers=handle_signals)
    finally:
        for job in background:
            job.cancel()
        outcomes = await asyncio.gather(*background, return_exceptions=True)
        await station.client.modem.close()
        if console is not None:
            console.close()
    failed = [o for o in outcomes if isinstance(o, Exception)]
    if failed:
        # The operator or the attacker broke: a bug in the simulator, never a result.
        raise failed[0]
    return code


def run_scenario(
    scn: Scenario,
    seed: int | None = None,
    log_dir: Path = Path("runs"),
    config_path: Path = DEFAULT_CONFIG,
    realtime: bool = False,
    progress: Progress | None = None,
    prepare_world: Callable[[SimWorld], None] | None = None,
    handle_signals: bool = False,
    meter: TickMeter | None = None,
) -> dict[str, Any]:
    """Run `scn` and return its summary (see hw_sim.summary).

    prepare_world: called on the simulated robot before the daemon starts (fault injection).
    handle_signals: SIGINT/SIGTERM stop the daemon as on the robot (motors first, then logs).
    meter: measures the mission's daemons (hw_sim/tick_meter.py; the benchmark's).
    """
    seed = scn.seed if seed is None else seed
    loop: asyncio.AbstractEventLoop = asyncio.new_event_loop() if realtime else VirtualTimeLoop()
    loop_errors: list[str] = []

    def collect(_: asyncio.AbstractEventLoop, context: dict[str, Any]) -> None:
        # An exception in a callback or a future nobody awaited is a bug, never a result.
        loop_errors.append(f"{context.get('message')}: {context.get('exception')!r}")
        log.error("event loop: %s", loop_errors[-1])

    loop.set_exception_handler(collect)
    run_dir = log_dir / f"{scn.name}-seed{seed}"
    state_dir = run_dir / "state"
    wall_start = time.perf_counter()
    try:
        for old in ("telemetry.csv", "events.jsonl"):  # a rerun replaces the last run's logs
            (run_dir / old).unlink(missing_ok=True)
        plant = scn.plant_for(seed)
        key = make_state_files(state_dir, seed)
        media_dir = run_dir / "media"
        shutil.rmtree(media_dir, ignore_errors=True)  # a rerun replaces the last run's footage
        cfg = sim_config(load_config(config_path, scn.config_overrides), state_dir, media_dir)
        channel = AcousticChannel(
            np.random.default_rng([seed, 0xAC]),
            loop.call_at,
            loop.time,
            loss=scn.link.loss,
            corrupt=scn.link.corrupt,
            range_m=scn.link.range_m,
        )
        world = SimWorld(
            plant,
            loop.time,
            scn.start_depth_m,
            scn.start_heading_deg,
            seed,
            channel,
            cfg.link.address,
            bus_timing=BusTiming(clock_hz=cfg.sensors.i2c_clock_hz),
            on_wire=loop.advance_held if isinstance(loop, VirtualTimeLoop) else None,
        )
        disk = SimDisk(scn.world.disk_free_mb)
        if scn.zeroed_on_deck:
            deck = Daemon(cfg, _platform(world, world.modem, loop, disk), run_dir / "deck")
            with vendor_sleeps_on(loop):
                loop.run_until_complete(_zero_on_deck(world, deck))
        if prepare_world is not None:
            prepare_world(world)
        station = _surface_station(
            world, cfg, key, state_dir, loop, seed, scn.link.retries, scn.link.range_m
        )
        camera = sim_camera(cfg.camera, world, scn.world, loop) if scn.world.camera else None
        platform = _platform(world, world.modem_port_override or world.modem, loop, disk, camera)
        bus_worker = platform.worker
        assert isinstance(bus_worker, SimBusWorker)
        recorder = _Recorder(world, int(scn.duration_s * cfg.control.rate_hz) + 100)
        observer: Callable[[Mapping[str, Any]], None] = recorder
        if meter is not None:
            meter.attach(loop, world.bus, platform)
            observer = meter.tick_observer(recorder)

        def make_daemon(restarts: int) -> Daemon:
            folder = run_dir if restarts == 0 else run_dir / f"restart-{restarts}"
            daemon = Daemon(cfg, platform, folder)
            daemon.tick_observers.append(observer)
            return daemon

        run = _Run([make_daemon(0)], make_daemon, recorder, bus_worker, disk)
        with vendor_sleeps_on(loop):
            code = loop.run_until_complete(
                _mission(run, world, station, scn, recorder, progress, realtime, handle_signals)
            )
    except WallClockSleepError as err:  # the message names the caller that slept
        raise SimRunError(str(err)) from err
    finally:
        gc.collect()  # futures nobody awaited report their exception when collected
        loop.close()
    wall_s = time.perf_counter() - wall_start
    if code != 0:
        raise SimRunError(f"daemon exited with code {code}: {run.current.exit_reason}")
    origin = recorder.origin_s
    summary = summarize(
        recorder.records(),
        scn,
        seed=seed,
        wall_s=wall_s,
        i2c_bytes=world.bus.total_bytes,
        failsafes=[
            {**f, "at_s": round(f["at_s"] - origin, 2)} for d in run.daemons for f in d.failsafe_log
        ],
        log_path=str(run_dir / "telemetry.csv"),
        tick_period_s=1.0 / cfg.control.rate_hz,
    )
    summary["i2c_by_device"] = device_figures(world, summary["ticks"], summary["sim_s"])
    summary["thread_hops_per_tick"] = (
        round(run.bus_worker.calls / summary["ticks"], 2) if summary["ticks"] else None
    )
    summary["link"] = link_summary(station, run.daemons, channel, origin)
    summary["plant"] = plant_summary(scn, plant)
    drift_pa = plant.pressure_drift_pa_per_h * scn.duration_s / 3600.0
    summary["weather"] = {
        "air_pressure_hpa": round(plant.surface_pressure_pa / 100.0, 2),
        "drift_hpa_per_h": round(plant.pressure_drift_pa_per_h / 100.0, 3),
        # how far the weather alone moves a depth reading over the run, m of water
        "drift_m": round(abs(drift_pa) / (plant.water_density_kgm3 * G_MPS2), 4),
    }
    summary["camera"] = camera_summary(media_dir, run_dir)
    summary["restarts"] = len(run.daemons) - 1
    summary["loop_errors"] = loop_errors
    summary["signals"] = [
        {
            "at_s": round(stop["t_s"] - origin, 2),
            "signal": name,
            "motors_zero_after_s": stop["motors_zero_after_s"],
        }
        for name, stop in run.signals
    ]
    return summary


def device_figures(world: SimWorld, ticks: int, sim_s: float) -> dict[str, dict[str, float]]:
    """Per chip: transactions and payload bytes per control tick, and its share of the wire (%)."""
    if ticks == 0 or sim_s <= 0.0:
        return {}
    return {
        name: {
            "transactions_per_tick": round(stats.transactions / ticks, 2),
            "bytes_per_tick": round((stats.bytes_written + stats.bytes_read) / ticks, 1),
            "busy_pct": round(100.0 * stats.busy_s / sim_s, 2),
        }
        for name, stats in world.bus_stats().items()
    }


def plant_summary(scn: Scenario, plant: PlantParams) -> dict[str, Any]:
    """The robot the run flew: the preset, and how it differs from the design."""
    return {
        "preset": scn.plant_preset,
        "motor_gains": [round(g, 3) for g in plant.motor_gains],
        "axis_tilt_deg": [
            round(math.degrees(math.acos(min(1.0, sum(a * n for a, n in zip(ax, nominal))))), 2)
            for ax, nominal in zip(plant.motor_axes_b, FACE_NORMALS_B)
        ],
        "cm_offset_m": [round(v, 4) for v in plant.cm_offset_m],
        "added_mass_kg": round(plant.added_mass_kg, 3),
        "mag_hard_iron_ut": [round(v, 2) for v in plant.mag_hard_iron_ut],
    }


def _reply_word(order: Order) -> str | None:
    if order.reply is None:
        return None
    reason = order.reply.reason
    return "ACK" if reason is None else f"NAK {reason.name}"


def link_summary(
    station: SurfaceStation, daemons: list[Daemon], channel: AcousticChannel, origin_s: float
) -> dict[str, Any]:
    """What crossed the water: the operator's orders, the robot's verdicts, the attacker's."""
    links = [d.link for d in daemons if d.link is not None]
    operator_frames = {bytes(f) for f in station.client.sent_frames}
    executed = [f for link in links for f in link.executed_frames]
    executed_seqs: dict[int, list[int]] = {}  # command number -> seqs the robot executed
    executed_at: dict[int, float] = {}  # command number -> when the robot executed it, s
    for link in links:
        for number, seq, t_s in link.executed_log:
            executed_seqs.setdefault(number, []).append(seq)
            executed_at.setdefault(number, t_s - origin_s)
    # An attacker frame counts as accepted if the robot executed a frame the operator never sent,
    # or executed one of the operator's command numbers more than once (a successful replay).
    foreign = sum(1 for f in executed if f not in operator_frames)
    twice = sum(len(seqs) - 1 for seqs in executed_seqs.values())
    orders = station.orders
    robot = channel.stats.airtime_by_sender.get(station.client.robot_address, 0.0)
    return {
        "sent": len(orders),
        "unfinished": station.scheduled - len(orders),  # cut off by the scenario's end
        "acked": sum(1 for _, o in orders if o.reply is not None),
        "executed_orders": sum(1 for _, o in orders if o.outcome is Outcome.EXECUTED),
        "unknown": sum(1 for _, o in orders if o.outcome is Outcome.UNKNOWN),
        "superseded": sum(1 for _, o in orders if o.outcome is Outcome.SUPERSEDED),
        "still_live": sum(1 for _, o in orders if o.outcome.live),
        "retries": station.client.stats.retries,
        "transmissions": station.client.stats.transmissions,
        "broadcasts": station.client.stats.broadcasts,
        "executed": sum(link.stats.executed for link in links),
        "answered_retries": sum(link.stats.retries for link in links),
        "stale": sum(link.stats.stale for link in links),
        "rejected": sum(link.stats.rejected for link in links),
        "attacker_sent": len(station.attacker.sent),
        "attacker_accepted": foreign + twice,
        "attacker_done_s": None
        if station.attacker.done_s is None
        else round(station.attacker.done_s - origin_s, 2),
        "airtime_s": round(channel.stats.airtime_s, 2),
        "airtime_by_sender_s": {
            _sender_name(station, a): round(t, 2)
            for a, t in sorted(channel.stats.airtime_by_sender.items())
        },
        "robot_airtime_share": round(robot / channel.stats.airtime_s, 4)
        if channel.stats.airtime_s
        else 0.0,
        "collided": channel.stats.collided,
        "exchanges": [
            {
                "at_s": c.at_s,
                "sent_s": round(o.submitted_s - origin_s, 2),
                "command": type(o.command).__name__.removesuffix("Command").lower(),
                "outcome": o.outcome.value,
                "reply": _reply_word(o),
                "attempts": o.attempts,
                "transmissions": o.transmissions,
                "numbers": list(o.numbers),
                "executed_ids": sorted(s for n in o.numbers for s in executed_seqs.get(n, [])),
                # when the robot carried it out (the console may learn it later, or never)
                "executed_at_s": next(
                    (round(executed_at[n], 2) for n in o.numbers if n in executed_at), None
                ),
                "elapsed_s": None if o.ended_s is None else round(o.ended_s - o.submitted_s, 2),
                "ended_s": None if o.ended_s is None else round(o.ended_s - origin_s, 2),
                "range_m": None if o.range_m is None else round(o.range_m, 2),
                # what the reply's status said of the camera (README: Camera)
                "camera": None if o.reply is None else _camera_word(o.reply.status),
                # what a reply to REPORT added (link/frames.py Report)
                "report": None
                if o.reply is None or o.reply.report is None
                else _report_fields(o.reply.report),
            }
            for c, o in orders
        ],
    }


def _report_fields(report: Report) -> dict[str, Any]:
    """A report as the summary keeps it: failed motors, each motor's verdict and gain (self-test
    run), the shares (None: unknown) and the suspect (0: none)."""
    return {
        "failed_motors": sorted(report.failed_motors),
        "verdicts": [v.name.lower() for v, _ in report.motors],
        "gains": [round(g, 2) for _, g in report.motors],
        "shares": list(report.shares),
        "suspect": report.suspect,
    }


def _camera_word(status: Status) -> str:
    if status.camera_fault:
        return "fault"
    return "recording" if status.recording else "idle"


def _sender_name(station: SurfaceStation, address: int) -> str:
    if address == station.modem.address:
        return "surface"
    if address == station.client.robot_address:
        return "robot"
    if address == ATTACKER_ADDRESS:
        return "attacker"
    return f"modem{address:03d}"


def print_progress(done_s: float, total_s: float) -> None:
    print(f"  {done_s:6.0f} / {total_s:.0f} s simulated", file=sys.stderr, flush=True)
