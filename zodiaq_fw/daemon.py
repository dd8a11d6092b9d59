"""The daemon: asyncio composition of sensor tasks, the control tick, health checks, commands, logs.

Each sensor has its own task and rate; its samples go to the Estimator (control/estimation.py),
which rejects implausible ones. The control tick (default 20 Hz) builds the safety snapshot, lets
the helm decide (failsafes first), runs the pilot and writes the motors. A failed read is a
missing sample, not a crash; a part that keeps failing is set up again. Every exit path stops
the motors first, then flushes the logs.
"""

from __future__ import annotations

import asyncio
import dataclasses
import logging
import math
import signal
from collections.abc import Awaitable, Callable, Mapping
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from zodiaq_fw.camera import CHECK_S as CAMERA_CHECK_S
from zodiaq_fw.camera import Camera
from zodiaq_fw.command_link import CommandLink
from zodiaq_fw.config import Config, config_to_dict
from zodiaq_fw.control.allocation_ft import FtModel, can_hold
from zodiaq_fw.control.compass_cal import CompassCal, CompassFit
from zodiaq_fw.control.controllers import CascadeGains
from zodiaq_fw.control.depth_zero import DepthZero, choose_zero
from zodiaq_fw.control.estimation import Estimate, Estimator, EstimatorParams
from zodiaq_fw.control.health import PartHealth
from zodiaq_fw.control.helm import Helm
from zodiaq_fw.control.modes import Mode, Setpoints
from zodiaq_fw.control.motor_monitor import MonitorModel, MonitorParams, MonitorStep, MotorMonitor
from zodiaq_fw.control.motor_selftest import Model, MotorCal, SelftestReport
from zodiaq_fw.control.pilot import Pilot, PilotOutput, PilotParams
from zodiaq_fw.control.safety import (
    ENV_MAX_AGE_S,
    Action,
    FailsafeKind,
    Firing,
    Snapshot,
    unclean_restart,
)
from zodiaq_fw.drivers.nanomodem import Nanomodem
from zodiaq_fw.durable import replace_durably
from zodiaq_fw.errors import AuthError, DeviceNotFoundError, HardwareError, LinkError
from zodiaq_fw.geometry import N_MOTORS, PairMixingModel, face_normals_rule
from zodiaq_fw.hal import (
    DepthSensor,
    EnvSensor,
    ImuSensor,
    MotorOutput,
    Platform,
    read_compass,
    read_motor_cal,
    read_saved_zero,
    save_compass,
    save_motor_cal,
    save_zero,
)
from zodiaq_fw.link.commands import Command, CommandLimits, NakReason
from zodiaq_fw.link.frames import MotorVerdict, Report, Status
from zodiaq_fw.link.keyfile import SequenceStore, load_key
from zodiaq_fw.logs import EventLog, TelemetryLog, prune_old_runs
from zodiaq_fw.notify import SystemdNotifier
from zodiaq_fw.watchdog import LoopWatchdog

log = logging.getLogger(__name__)
_T = TypeVar("_T")

TickObserver = Callable[[Mapping[str, Any]], None]

# Largest planar acceleration an operator may ask for (m/s^2): far beyond what 12 flagella give,
# so only nonsense is refused.
MAX_PLANAR_ACCEL_MPS2 = 0.1
# Every motor HAT's MODE1 (a reset shows there) and the inputs of its motor told most since they
# were last read (a chip that stopped taking writes shows there) are read back this often, and the
# IMU's mode register (s); every HAT's whole set-up and drive registers every FULL_HAT_CHECK_S (68
# bytes a HAT: once a second that was 4 % of the 50 kHz bus).
HEALTH_CHECK_S = 1.0
FULL_HAT_CHECK_S = 10.0
# A part that fails this many reads (or gives this many implausible samples) in a row is set up
# again before the next read.
RECOVER_AFTER = 2
# A failing part is read again after this, not a whole period later (s).
RETRY_S = 0.2
# A failing HAT is checked this often (s), and lost once it has failed for HAT_LOST_S: a short
# fault is ridden through, a brown-out is set up again within a tenth of a second of answering.
HAT_RETRY_S = 0.1
HAT_LOST_S = 1.0
# ... or once it has failed for half of this window (s): a HAT that fails again and again, each
# time for less than HAT_LOST_S (NACKing 0.9 s of every 1.1 s), leaves its motors undriven most
# of the time. Ten seconds: a few brown-outs in a row are set up again and ridden through. After
# a failure it is checked every HAT_RETRY_S for the window (quick checks: 11 bytes each).
HAT_FLAP_WINDOW_S = 10.0
# The modem is DEGRADED from its first failed `$?` poll and LOST once it has failed this long (s):
# a few polls (command_link.RETRY_POLL_S apart) after the ack timeout of the first.
MODEM_LOST_S = 3.0
# The file in the state directory that keeps the motors declared failed (MOTOR_STATE), one
# number a line: a restart mid-dive must not drive a motor the operator said is broken.
FAILED_MOTORS_FILE = "failed_motors"
# A lost HAT may be flown on (safety.hat_lost_action: continue) only if the other motors still give
# this much heave (N) and, beside it, yaw torque (N m), each way: about a quarter of what the pair
# law gives at the cap (model.md 4), room for the buoyancy error and the loops' corrections.
HOLD_FORCE_N = 0.02
HOLD_TORQUE_NM = 0.0015
# The file in the state directory that says a dive is in progress (removed on a clean stop).
DIVE_MARKER = "dive_in_progress"
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT)
HAT_PARTS = ("hat0", "hat1", "hat2")
# Every part whose faults are reported (once each way) and whose health is logged.
PARTS = ("ms5837", "bno055", "sht31", *HAT_PARTS, "modem", "motors", "telemetry")
MIB = 1 << 20
# Longest wait for the camera to close its segment at shutdown (after the motors), s.
CAMERA_CLOSE_S = 5.0


def command_limits(cfg: Config) -> CommandLimits:
    """What the robot accepts from the operator (the scenario loader checks against it too)."""
    return CommandLimits(
        max_depth_m=cfg.safety.max_depth_m,
        cap=cfg.motors.cap,
        max_accel_mps2=MAX_PLANAR_ACCEL_MPS2,
    )


def _normals(cfg: Config) -> np.ndarray:
    return face_normals_rule() if cfg.motors.normals == "rule" else np.array(cfg.motors.normals)


def pilot_params(cfg: Config, gains: tuple[float, ...] | None = None) -> PilotParams:
    """The pilot's model and gains from the configuration; gains: each motor's thrust relative
    to the model (the motor self-test's), used by the ft allocation (the pair law ignores them)."""
    normals = _normals(cfg)
    mixing = PairMixingModel.build(
        normals, cfg.motors.k_f_nspr, cfg.motors.k_q_nmspr, np.array(cfg.robot.cm_offset_m)
    )
    d, h = cfg.control.depth, cfg.control.heading
    ft = None
    if cfg.control.allocation == "ft":
        cap_radps = cfg.motors.cap * cfg.motors.omega_max_radps
        ft = FtModel.build(
            normals,
            cfg.motors.k_f_nspr,
            cfg.motors.k_q_nmspr,
            np.array(cfg.robot.cm_offset_m),
            cap_radps,
            gains,
        )
    return PilotParams(
        mixing=mixing,
        mass_kg=cfg.robot.mass_kg,
        omega_max_radps=cfg.motors.omega_max_radps,
        cap=cfg.motors.cap,
        thrust_curve=cfg.motors.thrust_curve,
        depth=CascadeGains(
            kp_per_s=d.kp_per_s,
            kv_per_s=d.kv_per_s,
            ki_per_s=d.ki_per_s,
            rate_max=d.v_max_mps,
            accel_max=d.a_max_mps2,
            inertia=cfg.robot.mass_kg + cfg.robot.added_mass_kg,
            integral_limit=d.integral_limit_n,
        ),
        heading=CascadeGains(
            kp_per_s=h.kp_per_s,
            kv_per_s=h.kr_per_s,
            ki_per_s=h.ki_per_s,
            rate_max=h.r_max_radps,
            accel_max=h.alpha_max_radps2,
            inertia=cfg.robot.inertia_zz_kgm2,
            integral_limit=h.integral_limit_nm,
        ),
        blind_throttle=cfg.safety.blind_ascent_throttle,
        ft=ft,
        heave_drag=(cfg.robot.heave_drag_lin_nspm, cfg.robot.heave_drag_quad_nspm2),
        yaw_drag=(cfg.robot.yaw_drag_lin_nmspr, cfg.robot.yaw_drag_quad_nms2pr2),
        authority_margin=cfg.control.authority_margin,
        braking_margin=cfg.control.braking_margin,
    )


def selftest_model(cfg: Config) -> Model:
    """What the motor self-test compares the robot's response with (control/motor_selftest.py)."""
    return Model(
        normals_z=tuple(float(n[2]) for n in _normals(cfg)),
        k_f_nspr=cfg.motors.k_f_nspr,
        k_q_nmspr=cfg.motors.k_q_nmspr,
        omega_max_radps=cfg.motors.omega_max_radps,
        inertia_zz_kgm2=cfg.robot.inertia_zz_kgm2,
        mass_kg=cfg.robot.mass_kg + cfg.robot.added_mass_kg,
        cap=cfg.motors.cap,
    )


def monitor_model(cfg: Config, gains: tuple[float, ...] | None = None) -> MonitorModel:
    """What the failed-motor monitor predicts heave and yaw with (control/motor_monitor.py):
    the pilot's model; gains: the self-test's, as the ft allocator uses them."""
    r = cfg.robot
    return MonitorModel(
        normals=tuple((float(n[0]), float(n[1]), float(n[2])) for n in _normals(cfg)),
        k_f_nspr=cfg.motors.k_f_nspr,
        k_q_nmspr=cfg.motors.k_q_nmspr,
        omega_max_radps=cfg.motors.omega_max_radps,
        cap=cfg.motors.cap,
        thrust_curve=cfg.motors.thrust_curve,
        heave_mass_kg=r.mass_kg + r.added_mass_kg,
        heave_drag=(r.heave_drag_lin_nspm, r.heave_drag_quad_nspm2),
        inertia_zz_kgm2=r.inertia_zz_kgm2,
        yaw_drag=(r.yaw_drag_lin_nmspr, r.yaw_drag_quad_nms2pr2),
        gains=gains if gains is not None and cfg.control.allocation == "ft" else (1.0,) * N_MOTORS,
    )


def monitor_params(cfg: Config) -> MonitorParams:
    m = cfg.motors.monitor
    return MonitorParams(
        enabled=m.enabled,
        probe=cfg.control.allocation == "ft",  # the pair law cannot leave a motor out
        block_s=m.block_s,
        history_s=m.history_s,
        settle_s=m.settle_s,
        beta_suspect=m.beta_suspect,
        beta_dead=m.beta_dead,
        explained_min=m.explained_min,
        significance=m.significance,
        probe_s=m.probe_s,
        depth_err_m=m.depth_err_m,
        heading_err_deg=m.heading_err_deg,
        min_depth_m=m.min_depth_m,
    )


def estimator_params(cfg: Config) -> EstimatorParams:
    imu = cfg.sensors.imu
    return EstimatorParams(
        accel_noise_mps2=cfg.control.depth.accel_noise_mps2,
        bias_walk_mps2=cfg.control.depth.bias_walk_mps2,
        depth_noise_m=cfg.sensors.depth.noise_m,
        mag_gain=cfg.control.heading.mag_gain,
        water_pa_per_m=cfg.fluid.density_kgm3 * cfg.fluid.gravity_mps2,
        max_depth_m=cfg.safety.max_depth_m,
        fresh_s=cfg.control.sensor_timeout_s,
        heading_source=imu.heading_source,
        declination_deg=imu.declination_deg,
        compass=CompassCal(hard_iron_ut=imu.mag_hard_iron_ut),
        zero_samples=cfg.sensors.depth.zero_samples,
    )


class Daemon:
    """One run of the firmware on a platform; commands arrive through `execute` (the link)."""

    def __init__(self, cfg: Config, platform: Platform, run_dir: Path) -> None:
        self.cfg = cfg
        self.platform = platform
        self.run_dir = run_dir
        self.tick_observers: list[TickObserver] = []
        self.camera = Camera(
            cfg.camera,
            platform.camera,
            platform.camera_worker,
            platform.wall_time,
            self._event,
            absent=platform.camera_absent,
            free_bytes=platform.disk_free,
        )
        self.helm = Helm(
            command_limits(cfg),
            cfg.safety,
            zero_depth=self._zero_depth_here,
            compass=lambda: self.estimator.compass,
            camera=self.camera.request,
            failed_motors=frozenset(cfg.motors.failed),
            selftest_model=selftest_model(cfg),
        )
        self.link: CommandLink | None = None
        self.pilot = Pilot(pilot_params(cfg))
        self.monitor = MotorMonitor(monitor_model(cfg), monitor_params(cfg))
        self._monitor_out = MonitorStep((), (math.nan, math.nan), 0)
        self._verdicts = Report().motors  # the last self-test's, for REPORT replies
        self._shares: Shares = _NO_SHARES  # the closed loops' last
        self.motor_cal = MotorCal()  # in use (the config's wiring and model until one is loaded)
        self._hat_motors: dict[int, frozenset[int]] = {}  # HAT address -> its motors
        for w in cfg.motors.wiring:
            self._hat_motors[w.hat_address] = self._hat_motors.get(w.hat_address, frozenset()) | {
                w.motor
            }
        self._failed: frozenset[int] = frozenset()  # applied to the pilot
        self._failed_mask = 0  # its telemetry bits (failed_mask)
        self._declared_kept = self.helm.failed_motors  # as in FAILED_MOTORS_FILE
        self._holds: dict[frozenset[int], bool] = {}  # can_hold per failed set, once each
        self.estimator = Estimator(estimator_params(cfg))
        self.depth_sensor = DepthSensor(cfg, platform)
        self.imu = ImuSensor(cfg, platform)
        self.env = EnvSensor(cfg, platform)
        self.motors = MotorOutput(cfg, platform)
        self.watchdog = LoopWatchdog(self.motors.stop_now, cfg.safety.loop_stall_s)
        self.state_dir = Path(cfg.sensors.depth.zero_file).parent
        self._env_new = False
        self._est: Estimate | None = None
        self._last_out: PilotOutput | None = None
        self._ready_s: float | None = None
        self.ready = asyncio.Event()  # set once depth and heading estimates exist
        self._ticking = asyncio.Event()  # set by the first control tick (the camera waits for it)
        self._camera_job: asyncio.Task[None] | None = None
        self.failsafe_log: list[dict[str, Any]] = []  # {at_s (loop time), kind, action, cause}
        self.exit_reason = ""  # why run() returned non-zero, one line
        self._stop = asyncio.Event()
        self._stop_reason = ""
        self._killed = False
        self._health = {part: PartHealth() for part in PARTS}
        for part in HAT_PARTS:
            self._health[part].lost_after_s = HAT_LOST_S
            self._health[part].flap_window_s = HAT_FLAP_WINDOW_S
        self._health["modem"].lost_after_s = MODEM_LOST_S
        self._loop_stalled = False
        # The dive marker was there at start: a dive was in progress when the last process died.
        # Such a start runs without the parts that do not answer (the failsafes act on them), and
        # surfaces unless it finds itself out of the water (_check_unclean_start).
        self._unclean_start = False
        self._unclean_pending = False  # its surfacing not decided yet
        self._first_tick_s: float | None = None
        self._dive_marked = False
        self._next_mode_check_s = -math.inf
        self._mag_calibrated = cfg.sensors.imu.heading_source != "fusion"
        self._background: set[asyncio.Task[None]] = set()
        self._flushes: set[asyncio.Task[None]] = set()  # telemetry rows on their way to the card
        self._loop: asyncio.AbstractEventLoop | None = None
        self._notify = SystemdNotifier()
        self.events: EventLog | None = None
        self.telemetry: TelemetryLog | None = None

    # -- lifecycle -------------------------------------------------------------------------
    def request_stop(self, reason: str) -> None:
        self._stop_reason = reason
        self._stop.set()

    def kill(self) -> None:
        """The simulator's SIGKILL: stop at once, leaving motors, marker and buffers as they are."""
        self._killed = True
        self.request_stop("killed")

    @property
    def killed(self) -> bool:
        return self._killed

    async def run(self, install_signal_handlers: bool = False) -> int:
        """Run until stopped; returns the process exit code."""
        loop = self._loop = asyncio.get_running_loop()
        self.run_dir.mkdir(parents=True, exist_ok=True)
        logs = self.cfg.logging
        self._prune_logs()
        self.events = EventLog(
            self.run_dir / "events.jsonl",
            max_file_bytes=int(logs.max_file_mb * MIB),
            on_rotate=self._log_rotated,
        )
        self.telemetry = TelemetryLog(
            self.run_dir / "telemetry.csv",
            extra_columns=self.platform.truth_columns,
            flush_s=logs.flush_s,
            max_file_bytes=int(logs.max_file_mb * MIB),
            on_rotate=self._log_rotated,
            hand_off=self._flush_telemetry,
        )
        if install_signal_handlers:
            for sig in STOP_SIGNALS:
                loop.add_signal_handler(sig, self.request_stop, sig.name)
        tasks: list[asyncio.Task[None]] = []
        code = 0
        try:
            self._unclean_start = self._unclean_pending = (self.state_dir / DIVE_MARKER).exists()
            # Motors first: known stopped before anything else can fail (a previous run may have
            # been killed with them turning); a missing HAT does not keep the others turning.
            await self._start_motors()
            self.link = self._build_link()
            await self._start_sensors()
            self._event(
                "start", f"daemon running, log in {self.run_dir}", config=config_to_dict(self.cfg)
            )
            if self.link is not None:
                tasks.append(asyncio.create_task(self.link.run()))
            depth_hz = self.cfg.sensors.depth.rate_hz
            tasks += [
                asyncio.create_task(self._sensor_task("ms5837", self._read_depth, depth_hz)),
                asyncio.create_task(
                    self._sensor_task("bno055", self._read_imu, self.cfg.sensors.imu.rate_hz)
                ),
                asyncio.create_task(
                    self._sensor_task("sht31", self._read_env, self.cfg.sensors.env.rate_hz)
                ),
                asyncio.create_task(self._health_task()),
                asyncio.create_task(self._control_task()),
            ]
            self.watchdog.start()
            self._camera_job = asyncio.create_task(self._run_camera())
            stop_wait = asyncio.create_task(self._stop.wait())
            done, _ = await asyncio.wait([*tasks, stop_wait], return_when=asyncio.FIRST_COMPLETED)
            stop_wait.cancel()
            for task in done:
                if task is not stop_wait and not task.cancelled() and task.exception() is not None:
                    exc = task.exception()
                    self.exit_reason = f"task failed: {exc!r}"
                    self._event("crash", self.exit_reason, level="error")
                    log.error("task failed", exc_info=exc)
                    code = 1
        except (HardwareError, LinkError) as err:
            self.exit_reason = str(err)
            self._event("fault", self.exit_reason, level="error")
            code = 2 if isinstance(err, AuthError) else 1
        except Exception as err:  # a bug: motors stop below, the journal gets the traceback
            self.exit_reason = f"unexpected error: {err!r}"
            log.exception("start-up failed")
            self._event("crash", self.exit_reason, level="error")
            code = 1
        finally:
            await self._shutdown(tasks, code)
            if install_signal_handlers:
                for sig in STOP_SIGNALS:
                    loop.remove_signal_handler(sig)
        return code

    async def _shutdown(self, tasks: list[asyncio.Task[None]], code: int) -> None:
        """Motors to zero first (the one bus worker runs calls in order, and set() refuses once
        stopping began, so no tick can restart them), then every task, then the logs."""
        if not self._killed:
            await self._stop_motors()
        if self._camera_job is not None:
            self._camera_job.cancel()
            await asyncio.gather(self._camera_job, return_exceptions=True)
            if not self._killed:
                await self._stop_camera()
        for task in [*tasks, *self._background]:
            task.cancel()
        await asyncio.gather(*tasks, *self._background, return_exceptions=True)
        await asyncio.gather(*self._flushes)  # each catches its errors; none is cancelled
        self.watchdog.close()
        assert self.telemetry is not None and self.events is not None
        if self._killed:
            return  # a killed process flushes nothing: the test reads what reached the disk
        if code == 0 and self._stop.is_set():
            await self._file_io(self._clear_dive_marker)
        self._notify.send("STOPPING=1")
        self._event("stop", f"daemon stopped ({self._stop_reason or 'exit'})")
        for record in (self.telemetry, self.events):
            try:
                record.close()
            except OSError as err:  # a full card: the journal still has it
                log.error("closing %s: %s", record.path, err)

    async def _run_camera(self) -> None:
        """The camera starts once the control loop runs (a slow or failing camera never holds
        up the motors or the sensors)."""
        await self._ticking.wait()
        await self.camera.run()

    async def _stop_camera(self) -> None:
        try:
            await asyncio.wait_for(self.camera.close(), CAMERA_CLOSE_S)
        except TimeoutError:
            self._event("fault", "camera did not close its segment in time", level="error")

    async def _start_motors(self) -> None:
        missing = await self.motors.start()
        if not missing:
            self._event("motors", "all motors stopped")
            return
        assert self.motors.bank is not None
        bank = self.motors.bank
        unstopped = [m for a in missing for m in bank.motors_on(a)]
        self._event(
            "motors",
            f"motors stopped except M{', M'.join(map(str, unstopped))}: "
            + "; ".join(missing.values()),
            level="error",
        )
        if not self._unclean_start:
            raise DeviceNotFoundError(next(iter(missing.values())))
        # Mid-dive the remaining motors surface the robot; the health task sets the HAT up
        # again every HAT_RETRY_S and counts it lost from now (motor_hat_lost).
        self._event("motors", "started without it: a dive was in progress", level="error")

    def _build_link(self) -> CommandLink | None:
        """The acoustic command link; refuses to start on an unsafe key or a missing device."""
        port = self.platform.modem_port
        if port is None:
            return None
        link_cfg = self.cfg.link
        key = load_key(link_cfg.key_file)
        # Mid-dive a missing modem does not stop the start: the driver opens it once it is back.
        missing = isinstance(port, str) and "://" not in port and not Path(port).exists()
        if missing and not self._unclean_start:
            raise DeviceNotFoundError(
                f"Nanomodem: serial device {port} does not exist (link.serial_port)"
            )
        return CommandLink(
            Nanomodem(port, baudrate=link_cfg.baudrate),
            key,
            robot_address=link_cfg.address,
            surface_address=link_cfg.surface_address,
            sequence=SequenceStore(link_cfg.sequence_file),
            execute=lambda cmd: self.execute(cmd, source="link"),
            status=self.status,
            save=self.platform.file_worker.call,
            report=self.report,
        )

    async def _start_sensors(self) -> None:
        depth_cfg = self.cfg.sensors.depth
        now_unix_s = self.platform.wall_time()
        measured_pa = await self._start_part("ms5837", self._start_depth)
        if depth_cfg.surface_pressure_pa is not None:
            zero = DepthZero(depth_cfg.surface_pressure_pa, now_unix_s)
        else:
            safety = self.cfg.safety
            choice = choose_zero(
                measured_pa,
                read_saved_zero(Path(depth_cfg.zero_file)),
                now_unix_s,
                stale_after_s=safety.zero_max_age_s + safety.endurance_hard_s,
                water_pa_per_m=self.estimator.p.water_pa_per_m,
            )
            if choice.keep:
                await self._keep_zero(choice.zero)
            self._event("zero", choice.note, level="warning" if choice.doubtful else "info")
            zero = choice.zero
        self.estimator.set_zero(zero)
        self._load_compass()
        self._load_failed_motors()
        await self._load_motor_cal()
        await self._start_part("bno055", self.imu.start)
        await self._start_part("sht31", self.env.start)

    async def _start_depth(self) -> float | None:
        """Set the MS5837 up; the mean start-up pressure (Pa) when the zero is measured."""
        depth_cfg = self.cfg.sensors.depth
        await self.depth_sensor.start()
        if depth_cfg.surface_pressure_pa is not None:
            return None
        return await self.depth_sensor.mean_pressure(depth_cfg.zero_samples)

    async def _start_part(self, part: str, start: Callable[[], Awaitable[_T]]) -> _T | None:
        """Set a sensor up: what start returns; None if the part failed on an unclean start
        (else that raises). Its task sets it up again at its first read and every RETRY_S after,
        and the failsafes count it lost from the first tick."""
        try:
            return await start()
        except HardwareError as err:
            if not self._unclean_start:
                raise
            self._fault(part, f"{err}; started without it: a dive was in progress", "error")
            self._health[part].failures = RECOVER_AFTER  # the count that sets it up again
            return None

    async def _keep_zero(self, zero: DepthZero) -> None:
        try:
            await self._file_io(save_zero, Path(self.cfg.sensors.depth.zero_file), zero)
        except OSError as err:
            self._event("fault", f"cannot keep the depth zero: {err}", level="warning")

    def _load_failed_motors(self) -> None:
        """The config's failed motors and those declared before a restart (FAILED_MOTORS_FILE)."""
        path = self.state_dir / FAILED_MOTORS_FILE
        kept: set[int] = set()
        try:
            kept = {int(word) for word in path.read_text().split()}
        except FileNotFoundError:
            pass
        except (OSError, ValueError) as err:
            self._event("motors", f"cannot read {path}: {err}", level="warning")
        kept &= set(range(1, N_MOTORS + 1))
        if kept:
            self._event("motors", f"declared failed before: {_motor_list(kept)} (from {path})")
        self.helm.failed_motors = self._declared_kept = frozenset(self.cfg.motors.failed) | kept
        # What a HAT lost mid-dive leaves, worked out now, not in the tick it is lost in (a
        # search over spins and a zonotope each: tens of ms on the Pi).
        for motors in self._hat_motors.values():
            failed = self._declared_kept | motors
            self.pilot.axis_limits(sorted(failed))
            self._can_hold_set(failed)

    def _save_failed_motors(self, motors: frozenset[int]) -> None:
        self.state_dir.mkdir(parents=True, exist_ok=True)
        text = "".join(f"{m}\n" for m in sorted(motors))
        replace_durably(self.state_dir / FAILED_MOTORS_FILE, text.encode())

    async def _keep_failed(self, motors: frozenset[int]) -> None:
        try:
            await self._file_io(self._save_failed_motors, motors)
        except OSError as err:
            self._event("fault", f"cannot keep the failed motors: {err}", level="warning")

    def _update_failed(self, hats_lost: tuple[int, ...]) -> None:
        """The failed motors (declared, and those of lost HATs) to the pilot, logged; a change
        of the declared ones kept in FAILED_MOTORS_FILE. Identity checks: the helm replaces its
        set on a change, and this runs every tick."""
        declared = self.helm.failed_motors
        if declared is not self._declared_kept:
            self._declared_kept = declared
            self._spawn(self._keep_failed(declared))
        failed = declared
        for address in hats_lost:
            failed = failed | self._hat_motors.get(address, frozenset())
        if failed is self._failed or failed == self._failed:
            return
        self._failed = failed
        self._failed_mask = sum(_MOTOR_BITS[m - 1] for m in failed)
        self.pilot.set_failed(sorted(failed))
        note = _motor_list(failed) if failed else "none"
        lost = failed - declared
        note += f" (of lost HATs: {_motor_list(lost)})" if lost else ""
        self._event("motors", f"failed motors: {note}", failed=sorted(failed))

    def _load_compass(self) -> None:
        path = Path(self.cfg.sensors.imu.compass_file)
        try:
            cal = read_compass(path)
        except ValueError as err:
            self._event("compass", f"{err}: using sensors.imu.mag_hard_iron_ut", level="warning")
            return
        if cal is not None:
            self.estimator.set_compass(cal)
            self._event("compass", f"compass calibration loaded from {path}")

    async def _keep_compass(self, result: CompassFit | str) -> None:
        """Save a finished calibration, then use it (a failed one changes nothing)."""
        if isinstance(result, str):
            note = f"compass calibration failed: {result}; kept the one in use"
            self._event("compass", note, level="warning")
            return
        try:
            await self._file_io(save_compass, Path(self.cfg.sensors.imu.compass_file), result.cal)
        except OSError as err:
            self._event("fault", f"cannot keep the compass calibration: {err}", level="warning")
        self.estimator.set_compass(result.cal)
        cal = result.cal
        self._event(
            "compass",
            f"compass calibrated: {result.describe()}",
            hard_iron_ut=[round(v, 3) for v in cal.hard_iron_ut],
            soft_iron=[round(v, 4) for v in cal.soft_iron],
        )

    async def _load_motor_cal(self) -> None:
        path = Path(self.cfg.motors.calibration_file)
        try:
            cal = read_motor_cal(path)
        except ValueError as err:
            self._event("selftest", f"{err}: using the config's wiring and model", level="warning")
            return
        if cal is not None:
            await self._apply_motor_cal(cal)
            self._event("selftest", f"motor calibration loaded from {path}: {_cal_note(cal)}")

    async def _apply_motor_cal(self, cal: MotorCal) -> None:
        """Polarity fixes to the driver, gains to the allocator (ft; the pair law has none), the
        motors' stray field to the compass."""
        self.motor_cal = cal
        field = cal.mag_ut_per_throttle
        self.estimator.motor_field = field if any(any(v) for v in field) else None
        await self.motors.set_polarity_fix(cal.polarity)
        if self.pilot.params.ft is not None:
            self.pilot.params = pilot_params(self.cfg, cal.gains)
            self.monitor.model = monitor_model(self.cfg, cal.gains)

    async def _keep_selftest(self, result: SelftestReport | str) -> None:
        """Log the whole report, save the calibration it gives, then use it; dead motors are
        declared failed (kept like MOTOR_STATE's). A refused test changes nothing."""
        if isinstance(result, str):
            self._event("selftest", f"motor self-test failed: {result}", level="warning")
            return
        cal = self.motor_cal.updated(result)
        self._verdicts = tuple((MotorVerdict[r.verdict.upper()], r.gain) for r in result.motors)
        self._event(
            "selftest",
            f"motor self-test: {result.describe()}",
            level="info" if result.not_ok_mask == 0 else "warning",
            motors=[dataclasses.asdict(r) for r in result.motors],
            not_ok_mask=result.not_ok_mask,
            model_ratio=round(result.model_ratio, 4),
            polarity=list(cal.polarity),
            gains=list(cal.gains),
            mag_ut_per_throttle_measured=result.mag_ut_per_throttle,
            mag_effect_deg=result.mag_effect_deg,
            mag_ut_per_throttle=cal.mag_ut_per_throttle,
        )
        try:
            await self._file_io(save_motor_cal, Path(self.cfg.motors.calibration_file), cal)
        except OSError as err:
            self._event("fault", f"cannot keep the motor calibration: {err}", level="warning")
        await self._apply_motor_cal(cal)
        dead = frozenset(result.of("dead"))
        if dead - self.helm.failed_motors:
            self.helm.failed_motors = self.helm.failed_motors | dead
            self._event("helm", f"{_motor_list(dead)} declared failed by the self-test")

    async def _file_io(self, fn: Callable[..., None], *args: Any) -> None:
        await self.platform.file_worker.call(fn, *args)

    def _prune_logs(self) -> None:
        """Delete the oldest run logs until logging.min_free_mb is free (never this run's)."""
        try:
            gone = prune_old_runs(
                self.run_dir.parent, int(self.cfg.logging.min_free_mb * MIB), keep=self.run_dir
            )
        except OSError as err:
            log.error("pruning old run logs: %s", err)
            return
        for path in gone:
            log.warning("deleted old run log %s to keep logging.min_free_mb free", path)

    def _log_rotated(self, _part: Path) -> None:
        # On the file thread when a telemetry flush rotated the log: back to the loop first.
        assert self._loop is not None
        self._loop.call_soon_threadsafe(self._spawn_prune)

    def _spawn_prune(self) -> None:
        self._spawn(self._file_io(self._prune_logs))

    def _flush_telemetry(self, rows: bytes) -> None:
        """Due telemetry rows to the card on the file thread, so that no tick waits on its write
        and fsync (an SD card's fsync can take tens of ms). The file worker runs jobs in order."""
        assert self.telemetry is not None
        task = asyncio.ensure_future(self._write_rows(self.telemetry, rows))
        self._flushes.add(task)
        task.add_done_callback(self._flushes.discard)

    async def _write_rows(self, telemetry: TelemetryLog, rows: bytes) -> None:
        try:
            await self._file_io(telemetry.append_rows, rows)
        except OSError as err:  # keep flying; the fault is logged once
            self._fault("telemetry", f"telemetry log: {err}", level="error")
        else:
            self._recovered("telemetry", "telemetry log written again")

    def _mark_dive(self) -> None:
        self.state_dir.mkdir(parents=True, exist_ok=True)
        replace_durably(self.state_dir / DIVE_MARKER, b"a dive is in progress\n")

    def _clear_dive_marker(self) -> None:
        (self.state_dir / DIVE_MARKER).unlink(missing_ok=True)

    def _spawn(self, job: Awaitable[None]) -> None:
        task = asyncio.ensure_future(job)
        self._background.add(task)
        task.add_done_callback(self._background.discard)

    async def _stop_motors(self) -> None:
        try:
            await self.motors.stop_all()
        except HardwareError as err:
            self._event("fault", f"stopping motors: {err}", level="error")
        else:
            self._event("motors", "all motors stopped")

    def _event(self, kind: str, msg: str, level: str = "info", **extra: Any) -> None:
        now = asyncio.get_running_loop().time()
        getattr(log, level)("%s: %s", kind, msg)
        if self.events is None:
            return
        try:
            self.events.event(now, kind, msg, level=level, **extra)
        except OSError as err:  # a full SD card must not stop the robot; the journal has it
            log.error("event log: %s", err)

    def _fault(self, part: str, msg: str, level: str = "warning") -> None:
        """A part failed; reported once, not every tick, until it recovers."""
        if self._health[part].failed(asyncio.get_running_loop().time()):
            self._event("fault", msg, level=level, part=part)

    def _recovered(self, part: str, msg: str) -> None:
        if self._health[part].succeeded(asyncio.get_running_loop().time()):
            self._event("recovered", msg, part=part)

    # -- sensors ---------------------------------------------------------------------------
    async def _read_depth(self, failures: int) -> str:
        if failures >= RECOVER_AFTER:
            await self.depth_sensor.start()  # reset and PROM: also what a brown-out needs
        reading = await self.depth_sensor.read()
        reason = self.estimator.add_depth(reading, asyncio.get_running_loop().time())
        return f"MS5837 sample rejected: {reason}" if reason else ""

    async def _read_imu(self, failures: int) -> str:
        loop = asyncio.get_running_loop()
        if failures >= RECOVER_AFTER or not await self._imu_mode_ok(loop.time()):
            await self.imu.reconfigure()
        reason = self.estimator.add_imu(await self.imu.read(), loop.time())
        return f"BNO055 sample rejected: {reason}" if reason else ""

    async def _imu_mode_ok(self, now_s: float) -> bool:
        """Once a second: the mode register, and the chip's magnetometer calibration when the
        heading comes from its fusion (the magnetometer source uses the config's hard iron)."""
        if now_s < self._next_mode_check_s:
            return True
        self._next_mode_check_s = now_s + HEALTH_CHECK_S
        if self.cfg.sensors.imu.heading_source == "fusion":
            self._mag_calibrated = await self.imu.mag_calibrated()
        return await self.imu.mode_ok()

    async def _read_env(self, failures: int) -> str:
        if failures >= RECOVER_AFTER:
            await self.env.start()  # a stuck or freshly reset SHT31: set it up again
        temp_c, rh_pct = await self.env.read()
        reason = self.estimator.add_env(temp_c, rh_pct, asyncio.get_running_loop().time())
        self._env_new = not reason
        return f"SHT31 sample rejected: {reason}" if reason else ""

    async def _sensor_task(
        self, part: str, read: Callable[[int], Awaitable[str]], rate_hz: float
    ) -> None:
        """Read at rate_hz; a failure or an implausible sample counts towards a new set-up."""
        loop = asyncio.get_running_loop()
        period_s = 1.0 / rate_hz
        next_s = loop.time()
        health = self._health[part]
        while True:
            was_setting_up = health.failures >= RECOVER_AFTER
            try:
                problem = await read(health.failures)
            except HardwareError as err:
                problem = str(err)
            if problem:
                self._fault(part, problem)
            elif health.failing_since_s is not None:  # only the end of a run is reported
                set_up = " (set up again)" if was_setting_up else ""
                self._recovered(part, f"{part} answers again{set_up}")
            # A failing part is tried again soon, not a whole (SHT31: 2 s) period later.
            wait_s = min(period_s, RETRY_S) if health.failures else period_s
            next_s = max(next_s + wait_s, loop.time())
            await asyncio.sleep(next_s - loop.time())

    async def _health_task(self) -> None:
        """Once a second: every motor HAT checked (set up again if it lost its set-up), the
        modem's state, and the camera's checks (free disk, segment length)."""
        assert self.motors.bank is not None
        addresses = self.motors.bank.hat_addresses
        loop = asyncio.get_running_loop()
        next_s = dict.fromkeys(HAT_PARTS, loop.time())
        next_full_s = dict.fromkeys(HAT_PARTS, loop.time())
        failing = dict.fromkeys(HAT_PARTS, False)
        next_camera_s = loop.time()
        while True:
            now = loop.time()
            if now >= next_camera_s:
                self.camera.poll()
                next_camera_s = now + CAMERA_CHECK_S
            for part, address in zip(HAT_PARTS, addresses):
                if now >= next_s[part]:
                    # A HAT that failed its last check is read back whole and set up again until
                    # it passes: the quick check reads one motor, which may hold what it is told
                    # on a stuck chip, and so may all of them (MotorBank.hat_ok).
                    full = failing[part] or now >= next_full_s[part]
                    failing[part] = not await self._check_hat(part, address, full)
                    # Checked often while it fails, and for HAT_FLAP_WINDOW_S after: a HAT that
                    # fails again and again is timed to HAT_RETRY_S, so it is lost by its share.
                    flapping = self._health[part].failing_share(now) > 0.0
                    often = failing[part] or flapping
                    next_s[part] = now + (HAT_RETRY_S if often else HEALTH_CHECK_S)
                    if full and not failing[part]:
                        next_full_s[part] = now + FULL_HAT_CHECK_S
            if self.link is not None:
                problem = self.link.problem
                if problem:
                    self._fault("modem", f"Nanomodem: {problem}", level="error")
                else:
                    self._recovered("modem", "Nanomodem answers again")
            await asyncio.sleep(HAT_RETRY_S)

    async def _check_hat(self, part: str, address: int, full: bool) -> bool:
        """One HAT's health check; False while it fails (lost after HAT_LOST_S of that). It
        passes again only once a set-up's writes were seen to take (hal.MotorOutput.check_hat):
        a stuck chip's read-back may match what it is told, and a set-up's writes are ACKed."""
        try:
            result = await self.motors.check_hat(address, full)
        except HardwareError as err:
            self._fault(part, str(err), level="error")
            return False
        if result == "reinit":
            self._fault(part, f"motor HAT {address:#04x} had lost its set-up (brown-out?)")
            self._recovered(part, f"motor HAT {address:#04x} set up again")
        else:
            self._recovered(part, f"motor HAT {address:#04x} answers again")
        return True

    # -- control ---------------------------------------------------------------------------
    async def _control_task(self) -> None:
        loop = asyncio.get_running_loop()
        period_s = 1.0 / self.cfg.control.rate_hz
        next_s = due_s = loop.time()
        last_s = next_s
        while True:
            now = loop.time()
            await self._tick(now, now - last_s, late_s=now - due_s)
            last_s = now
            # A tick that overran makes the next one late (logged), not a burst of catch-ups.
            due_s = next_s + period_s
            next_s = max(due_s, loop.time())
            await asyncio.sleep(next_s - loop.time())

    def _snapshot(self, now: float, est: Estimate | None) -> Snapshot:
        """What the safety rules and the pre-arm checks see now."""
        e = self.estimator
        since = self._counted_from(now)
        env = e.env
        hull_age_s = self._hull_age_s(now)
        env_fresh = env is not None and hull_age_s <= ENV_MAX_AGE_S  # one age for all its uses
        link = self.link
        if link is None:
            link_age = None
        else:
            link_age = now - max(since, link.last_contact_s or -math.inf)
        hats_lost = self._hats_lost(now)
        return Snapshot(
            now_s=now,
            depth_m=est.depth_m if est is not None else None,
            depth_age_s=now - max(e.depth_valid_s, since),
            imu_age_s=now - max(e.imu_valid_s, since),
            hull_temp_c=env.temp_c if env is not None and env_fresh else None,
            hull_rh_pct=env.rh_pct if env is not None and env_fresh else None,
            link_age_s=link_age,
            armed_s=self.helm.armed_s(now),
            hats_lost=hats_lost,
            hats_lost_holdable=bool(hats_lost) and self._can_hold(hats_lost),
            loop_stalled=self._loop_stalled,
            mag_calibrated=self._mag_calibrated,
            zero_age_s=None if e.zero is None else e.zero.age_s(self.platform.wall_time()),
            link_key_loaded=link is not None,
            env_sample_new=self._env_new,
            hull_age_s=hull_age_s,
        )

    def _hull_age_s(self, now: float) -> float:
        """Seconds since the last valid hull reading, counted from _counted_from at the earliest:
        one age for the hull_sensor_lost failsafe and the sht31 health column."""
        env = self.estimator.env
        return now - max(env.t_s if env is not None else -math.inf, self._counted_from(now))

    def _counted_from(self, now: float) -> float:
        """Where the parts' ages start (loop time, s): ready, or the first tick while never
        ready (a part dead from the start is lost sensor_lost_s after it), or now before it."""
        if self._ready_s is not None:
            return self._ready_s
        return self._first_tick_s if self._first_tick_s is not None else now

    async def _tick(self, now: float, dt_s: float, late_s: float = 0.0) -> None:
        """One control tick at loop time now, dt_s after the last; late_s after it was due."""
        self.watchdog.feed()
        if self._first_tick_s is None:
            self._first_tick_s = now
            self._ticking.set()
        if self.watchdog.take_trip():
            self._loop_stalled = True
        vert_accel = self._last_out.vertical_accel_mps2 if self._last_out else 0.0
        est = self.estimator.step(now, dt_s, vert_accel)
        if est is not None and not self.ready.is_set():
            self._on_ready(now, est)
        if self._unclean_pending:
            self._check_unclean_start(now, est)
        self._est = est
        self._notify.watchdog(now)
        snap = self._snapshot(now, est)
        self._env_new = self._loop_stalled = False
        sp = self.helm.step(now, est, snap)
        self._update_failed(snap.hats_lost)
        for firing in self.helm.firings:
            self._failsafe(now, firing)
        for note in self.helm.take_notes():
            self._event("helm", note)
        if (compass := self.helm.take_compass()) is not None:
            self._spawn(self._keep_compass(compass))
        if (selftest := self.helm.take_selftest()) is not None:
            self._spawn(self._keep_selftest(selftest))
        if self.helm.armed_since_s is not None and not self._dive_marked:
            self._dive_marked = True
            self._spawn(self._file_io(self._mark_dive))
        if est is not None or sp.mode in (Mode.DIRECT, Mode.BLIND):
            out = self.pilot.step(dt_s, est or _NO_ESTIMATE, sp)
        else:
            out = self.pilot.off()  # closed loops with nothing known would steer blind
        self._last_out = out
        self._shares = out.scales if sp.mode in _CLOSED_LOOP and est is not None else _NO_SHARES
        self.estimator.throttles = out.throttles  # what the motors' stray field follows
        self._watch_motors(now, dt_s, est, sp, out)
        try:
            await self.motors.set(out.throttles)
        except HardwareError as err:
            self._fault("motors", str(err), level="error")
        else:
            self._recovered("motors", "motors answer again")
        if self.helm.mission is not None:  # a self-test's pulse must be driven to be judged
            self.helm.driven(now, self.motors.last_throttles)
        self._log_tick(now, est, sp, out, late_s)

    def _watch_motors(
        self, now: float, dt_s: float, est: Estimate | None, sp: Setpoints, out: PilotOutput
    ) -> None:
        """The failed-motor monitor's tick: its probe to the pilot for the next tick, its notes
        to the event log, a motor it finds failed declared as MOTOR_STATE would. Not with the
        pair law: it cannot leave a motor out, to probe it or to fly without it."""
        if self.pilot.params.ft is None:
            return
        if est is None:
            step = self.monitor.interrupt()
        else:
            step = self.monitor.step(
                now,
                dt_s,
                est,
                sp,
                out.wrench,
                out.throttles,
                out.scales,
                sorted(self._failed),
                mission=self.helm.mission is not None,
                failsafe=self.helm.safety.action is not Action.NONE,
            )
        self._monitor_out = step
        self.pilot.probe = step.probe
        for note in step.notes:
            self._event("monitor", note)
        if step.decision is not None:
            d = step.decision
            motor = d.motor
            self._event(
                "monitor",
                f"motor {motor} declared failed by the monitor",
                level="warning",
                motor=motor,
                beta=round(d.beta, 3),
                explained=round(d.explained, 3),
                runner_up=d.runner_up,
                runner_up_ratio=round(d.runner_up_ratio, 2),
                blocks=d.blocks,
                probes=d.probes,
                probe_loss=round(d.probe_loss, 3),
            )
            self.helm.failed_motors = self.helm.failed_motors | {motor}

    def _on_ready(self, now: float, est: Estimate) -> None:
        self.ready.set()
        self._ready_s = now
        self._notify.send("READY=1")
        self._event(
            "ready",
            f"estimates ready: depth {est.depth_m:.3f} m, heading {est.heading_deg:.1f} deg",
        )

    def _check_unclean_start(self, now: float, est: Estimate | None) -> None:
        """Each tick until decided, after a start with the dive marker: surface or not."""
        assert self._first_tick_s is not None
        depth_m = est.depth_m if est is not None else None
        waited_s = now - self._first_tick_s
        cause = unclean_restart(depth_m, waited_s, self.cfg.safety.sensor_lost_s)
        if cause is None:
            return
        self._unclean_pending = False
        if cause:
            self.helm.fire(FailsafeKind.UNCLEAN_RESTART, Action.SURFACE, cause, now)

    def _failsafe(self, now: float, firing: Firing) -> None:
        kind, action = firing.kind.label, firing.action.name
        self.failsafe_log.append({"at_s": now, "kind": kind, "action": action})
        self._event(
            "failsafe",
            f"{kind}: {firing.cause} -> {action}",
            level="error",
            failsafe=kind,
            action=action,
            cause=firing.cause,
        )

    # -- commands --------------------------------------------------------------------------
    def execute(self, cmd: Command, source: str = "operator") -> NakReason | None:
        """Carry out one command now; returns the refusal reason (then nothing changed)."""
        now = asyncio.get_running_loop().time()
        try:
            reason = self.helm.execute(cmd, now, self._est, self._snapshot(now, self._est))
        except Exception:  # a bug in one command must not take the link or the loop down
            log.exception("command %s failed", cmd)
            reason = NakReason.BUSY
        word = "accepted" if reason is None else f"refused ({reason.name})"
        level = "info" if reason is None else "warning"
        self._event("command", f"{word} {cmd} from {source}", level=level)
        for note in self.helm.take_notes():
            self._event("helm", note)
        return reason

    def _zero_depth_here(self) -> bool:
        """Take the recent pressures as zero depth (a ZERO_DEPTH command at the surface)."""
        surface_pa = self.estimator.recent_surface_pressure()
        if surface_pa is None:
            return False
        zero = DepthZero(surface_pa, self.platform.wall_time())
        self.estimator.set_zero(zero)
        self._spawn(self._keep_zero(zero))
        self._event("zero", f"depth zeroed at {surface_pa:.0f} Pa by command")
        return True

    def status(self) -> Status:
        """What an acoustic reply reports."""
        est = self._est
        return Status(
            depth_m=est.depth_m if est and est.depth_ok else None,  # unknown, not a guess
            heading_deg=est.heading_deg if est and est.heading_ok else None,
            mode=self.helm.mode_code,
            failsafes=self.helm.safety.mask,
            supply_v=self.link.supply_v if self.link else None,
            recording=self.camera.recording,
            camera_fault=bool(self.camera.fault),
        )

    def report(self) -> Report:
        """What a reply to REPORT adds: failed motors, the last self-test's verdicts and gains,
        the allocator's shares while the closed loops run (else unknown), the monitor's suspect."""
        return Report(
            failed_motors=self._failed,
            motors=self._verdicts,
            shares=self._shares,
            suspect=self._monitor_out.suspect,
        )

    def _can_hold(self, hats_lost: tuple[int, ...]) -> bool:
        """Whether the motors left with these HATs lost hold depth and heading (computed once
        per failed set: it builds a zonotope; the pair law cannot leave motors out: never)."""
        failed = self.helm.failed_motors
        for address in hats_lost:
            failed = failed | self._hat_motors.get(address, frozenset())
        return self._can_hold_set(failed)

    def _can_hold_set(self, failed: frozenset[int]) -> bool:
        if failed not in self._holds:
            ft = self.pilot.params.ft
            self._holds[failed] = ft is not None and can_hold(
                ft, sorted(failed), HOLD_FORCE_N, HOLD_TORQUE_NM
            )
        return self._holds[failed]

    def _hats_lost(self, now: float) -> tuple[int, ...]:
        lost = [p for p in HAT_PARTS if self._health[p].lost(now)]
        if not lost:
            return ()  # every tick: the HATs' addresses are looked up only when one is lost
        assert self.motors.bank is not None
        addresses = dict(zip(HAT_PARTS, self.motors.bank.hat_addresses))
        return tuple(addresses[p] for p in lost)

    def _health_codes(self, now: float) -> list[int | None]:
        """Per-part health for the telemetry row in its column order (ms5837, bno055, sht31, the
        HATs, modem; control/health.py codes); a sensor is lost once it gave no valid sample for
        safety.sensor_lost_s (the hull's: ENV_MAX_AGE_S)."""
        lost_s = self.cfg.safety.sensor_lost_s
        since = self._ready_s if self._ready_s is not None else now
        e = self.estimator
        h = self._health
        return [
            h["ms5837"].code(now, now - max(e.depth_valid_s, since) >= lost_s),
            h["bno055"].code(now, now - max(e.imu_valid_s, since) >= lost_s),
            h["sht31"].code(now, self._hull_age_s(now) > ENV_MAX_AGE_S),
            *[h[part].code(now) for part in HAT_PARTS],
            None if self.link is None else h["modem"].code(now),
        ]

    def _log_tick(
        self,
        now: float,
        est: Estimate | None,
        sp: Setpoints,
        out: PilotOutput,
        late_s: float,
    ) -> None:
        """One telemetry row (logs.py TELEMETRY_COLUMNS, in that order, then the platform's truth
        columns); thr_* are the commanded throttles, driven_mask what reached the HATs (the
        driver reports NaN where a write failed or the HAT failed a check and has not passed one
        since)."""
        env = self.estimator.env
        driven = self.motors.last_throttles
        closed_loop = sp.mode in _CLOSED_LOOP
        safety = self.helm.safety
        values: list[Any] = [
            now,
            sp.mode.value,
            est.depth_m if est and est.depth_ok else None,
            sp.depth_m if closed_loop else None,
            est.heading_deg if est and est.heading_ok else None,
            sp.heading_deg if closed_loop and sp.heading_hold else None,
            math.degrees(self.estimator.roll_rad),
            math.degrees(self.estimator.pitch_rad),
            sp.accel_x_mps2,
            sp.accel_y_mps2,
            *out.throttles,
            env.temp_c if env else None,
            env.rh_pct if env else None,
            safety.mask,
            safety.action.name,
            *self._health_codes(now),
            # t == t: not NaN (the cache holds NaN where a write failed, else a finite throttle)
            sum([bit for bit, t in zip(_MOTOR_BITS, driven) if t == t]),
            1000.0 * late_s,
            self._failed_mask,
            *out.wrench,
            *out.unallocated,
            *out.scales,
            int(self.camera.recording),
            # None, not NaN, before the monitor's first block (a NaN sends the row cell by cell)
            *[r if r == r else None for r in self._monitor_out.residual],
            self._monitor_out.probe[0] if self._monitor_out.probe else 0,
            self._monitor_out.suspect,
        ]
        if self.platform.truth is not None:
            truth = self.platform.truth()
            values += [truth[name] for name in self.platform.truth_columns]
        assert self.telemetry is not None
        row = self.telemetry.write_values(now, values)  # its flushes are _flush_telemetry's
        for observer in self.tick_observers:
            observer(row)


# Modes whose closed loops run: their setpoints are logged, their layers' shares reported.
_CLOSED_LOOP = frozenset({Mode.HOLD, Mode.SURFACE})
Shares = tuple[float | None, float | None, float | None]
_NO_SHARES: Shares = (None, None, None)

# driven_mask bits of motors 1..12, made once rather than every tick.
_MOTOR_BITS = tuple(1 << i for i in range(N_MOTORS))


def _motor_list(motors: frozenset[int] | set[int]) -> str:
    return ", ".join(f"M{m}" for m in sorted(motors))


def _cal_note(cal: MotorCal) -> str:
    reversed_ = {i for i, p in enumerate(cal.polarity, start=1) if p < 0}
    gains = " ".join(f"{g:.2f}" for g in cal.gains)
    stray = {i for i, v in enumerate(cal.mag_ut_per_throttle, start=1) if any(v)}
    return (
        f"reversed {_motor_list(reversed_) or 'none'}; gains {gains}; "
        f"stray field compensated for {_motor_list(stray) or 'none'}"
    )


# DIRECT and BLIND do not need an estimate; this stands in while the sensors have not answered.
_NO_ESTIMATE = Estimate(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, depth_ok=False, heading_ok=False)


def run_daemon(
    cfg: Config, platform: Platform, run_dir: Path, install_signal_handlers: bool = True
) -> int:
    """Blocking entry point used by `zodiaq-fw run` on the robot."""
    return asyncio.run(Daemon(cfg, platform, run_dir).run(install_signal_handlers))
