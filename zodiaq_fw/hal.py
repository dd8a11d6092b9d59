"""The upper hardware seam: role objects the daemon uses, built from config on a platform.

A Platform is the lower seam: one I2C bus object (busio + smbus2 surfaces), the worker that runs
blocking bus calls, and, in the simulator only, a source of true state for the log. On the robot the
worker is one thread per bus (it also serialises bus access and hosts slow inits); the
simulator's worker (hw_sim/bus_worker.py) runs jobs in the same order and holds each caller for
its wire time.
"""

from __future__ import annotations

import asyncio
import logging
import math
import queue
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, TypeVar

from zodiaq_fw.camera import CameraBackend, free_disk_bytes
from zodiaq_fw.config import Config
from zodiaq_fw.control.compass_cal import CompassCal
from zodiaq_fw.control.depth_zero import DepthZero
from zodiaq_fw.control.estimation import DepthReading
from zodiaq_fw.control.motor_selftest import MotorCal
from zodiaq_fw.drivers.bno055 import BNO055Imu, ImuReading
from zodiaq_fw.drivers.motors import MotorBank, MotorWiring
from zodiaq_fw.drivers.ms5837 import MS5837
from zodiaq_fw.drivers.nanomodem import ByteStream
from zodiaq_fw.drivers.sht31 import MEASURE_S, SHT31Env
from zodiaq_fw.durable import replace_durably
from zodiaq_fw.errors import ActuatorWriteError

log = logging.getLogger(__name__)
T = TypeVar("T")


class BusWorker(Protocol):
    async def call(self, fn: Callable[..., T], *args: Any) -> T: ...
    def close(self) -> None: ...


class ThreadBusWorker:
    """Runs blocking calls in one dedicated thread, in order (FIFO), each result handed back to
    the caller's event loop.

    A queue and call_soon_threadsafe rather than run_in_executor: the loop's side of a round trip
    then costs about half the CPU (26 against 50 us on the CI machine, hw_sim/benchmark.py), and
    the bus worker makes several a tick. A job once queued runs even if its caller is cancelled
    (the motors' last write, then their stop, still reach the HATs in order).
    """

    def __init__(self, name: str) -> None:
        self._jobs: queue.SimpleQueue[_Job | None] = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._serve, name=name, daemon=True)
        self._thread.start()

    async def call(self, fn: Callable[..., T], *args: Any) -> T:
        loop = asyncio.get_running_loop()
        future: asyncio.Future[T] = loop.create_future()
        self._jobs.put((loop, future, fn, args))
        return await future

    def close(self) -> None:
        """Run what is queued, then stop the thread (idempotent)."""
        if self._thread.is_alive():
            self._jobs.put(None)
            self._thread.join()

    def _serve(self) -> None:
        while (job := self._jobs.get()) is not None:
            loop, future, fn, args = job
            result: Any = None
            error: BaseException | None = None
            try:
                result = fn(*args)
            except BaseException as err:  # the caller's to handle, not this thread's end
                error = err
            try:
                loop.call_soon_threadsafe(_settle, future, result, error)
            except RuntimeError:  # the loop closed while the job ran: nobody is waiting
                pass


_Job = tuple[asyncio.AbstractEventLoop, "asyncio.Future[Any]", Callable[..., Any], tuple[Any, ...]]


def _settle(future: asyncio.Future[Any], result: Any, error: BaseException | None) -> None:
    """In the loop: a worker job's outcome to its caller (unless the caller gave up waiting)."""
    if future.cancelled():
        return
    if error is None:
        future.set_result(result)
    else:
        future.set_exception(error)


class InlineBusWorker:
    """Runs calls in the loop's thread: quick file I/O in the simulator, and tests."""

    async def call(self, fn: Callable[..., T], *args: Any) -> T:
        return fn(*args)

    def close(self) -> None:
        pass


TruthSource = Callable[[], Mapping[str, float]]


@dataclass
class Platform:
    """What the daemon runs on: the robot or the simulator."""

    i2c: Any
    bus_name: str
    worker: BusWorker
    modem_port: str | ByteStream | None = None  # serial device path, or a simulated modem
    file_worker: BusWorker = field(default_factory=lambda: InlineBusWorker())  # blocking file I/O
    truth: TruthSource | None = None  # simulator only: extra log columns of true state
    truth_columns: tuple[str, ...] = field(default=())
    wall_time: Callable[[], float] = time.time  # Unix s: ages that outlive a process (depth zero)
    camera: CameraBackend | None = None  # None: no camera (camera_absent says why)
    camera_worker: BusWorker = field(default_factory=lambda: InlineBusWorker())
    camera_absent: str = "no camera on this platform"
    disk_free: Callable[[Path], int] = free_disk_bytes  # free bytes where the camera writes


def pi_platform(cfg: Config) -> Platform:
    """The robot: /dev/i2c-N through smbus2, one worker thread for the bus, one for files and
    one for the camera (picamera2 is imported when the camera is opened, not here)."""
    from zodiaq_fw.drivers.camera import Picamera2Camera
    from zodiaq_fw.drivers.i2c_linux import LinuxI2C

    bus = LinuxI2C(cfg.sensors.i2c_bus)
    return Platform(
        i2c=bus,
        bus_name=f"i2c-{cfg.sensors.i2c_bus}",
        worker=ThreadBusWorker("i2c"),
        modem_port=cfg.link.serial_port,
        file_worker=ThreadBusWorker("files"),
        camera=Picamera2Camera(cfg.camera),
        camera_worker=ThreadBusWorker("camera"),
    )


class DepthSensor:
    """MS5837, pipelined: each read collects the conversion started by the one before.

    A pressure (D1) conversion is always in flight between reads, so a read is one bus job: take
    D1, start the next conversion. Temperature (D2) changes slowly; it is converted every
    `temperature_every` reads (the D1 then waits for it), and on the first read after a start or
    a failure. The loop awaits every conversion (asyncio.sleep): nothing sleeps in the worker.
    A reading is one read period old (the conversion ran right after the previous read).
    """

    def __init__(self, cfg: Config, platform: Platform) -> None:
        depth = cfg.sensors.depth
        self._worker = platform.worker
        self.driver = MS5837(
            platform.i2c,
            address=depth.address,
            model=depth.part.removeprefix("MS5837-"),
            bus_name=platform.bus_name,
            osr=depth.osr,
        )
        self._temperature_every = depth.temperature_every
        self._d1_in_flight = False
        self._d2: int | None = None
        self._since_d2 = 0  # reads since the last temperature conversion
        self._converted_at_s = 0.0  # loop time the conversion in flight is done

    async def start(self) -> None:
        """Reset and load the PROM (also the recovery after a brown-out: the datasheet wants a
        reset after every power-on to load the PROM into the chip's registers)."""
        self._d1_in_flight, self._d2 = False, None
        await self._worker.call(self.driver.reset)
        await asyncio.sleep(self.driver.RESET_TIME_S)
        await self._worker.call(self.driver.load_prom)

    async def read(self) -> DepthReading:
        """One pressure and temperature reading; a failed one restarts the pipeline."""
        try:
            return await self._read()
        except BaseException:
            self._d1_in_flight = False
            raise

    async def _read(self) -> DepthReading:
        driver, worker = self.driver, self._worker
        if not self._d1_in_flight:
            self._d2 = None
            await worker.call(driver.start_pressure)
            self._converted_at_s = self._loop_s() + driver.conversion_time_s
            self._d1_in_flight = True
        if self._d2 is None or self._since_d2 + 1 >= self._temperature_every:
            d1 = await self._collect(driver.start_temperature)
            self._d2 = await self._collect(driver.start_pressure)
            self._since_d2 = 0
        else:
            d1 = await self._collect(driver.start_pressure)
            self._since_d2 += 1
        self._d1_in_flight = True
        pressure_pa, temperature_c = driver.compute(d1, self._d2)
        return DepthReading(pressure_pa, temperature_c, d1, self._d2)

    async def _collect(self, start_next: Callable[[], None]) -> int:
        """The conversion in flight (waited for if it is not done), and the next one started."""
        await asyncio.sleep(max(0.0, self._converted_at_s - self._loop_s()))
        value = await self._worker.call(_collect_and_start, self.driver.read_adc, start_next)
        self._converted_at_s = self._loop_s() + self.driver.conversion_time_s
        return value

    @staticmethod
    def _loop_s() -> float:
        return asyncio.get_running_loop().time()

    async def mean_pressure(self, samples: int) -> float:
        """Mean of `samples` pressure readings (Pa)."""
        pressures = [(await self.read()).pressure_pa for _ in range(samples)]
        return sum(pressures) / len(pressures)


def read_saved_zero(path: Path) -> DepthZero | None:
    """The zero kept in `path`: "pressure_pa [taken_unix_s]"; None if none or unreadable."""
    try:
        fields = path.read_text().split()
        pressure_pa = float(fields[0])
        taken_s = float(fields[1]) if len(fields) > 1 else None
    except (OSError, ValueError, IndexError):
        return None
    if not (math.isfinite(pressure_pa) and pressure_pa > 0.0):
        return None
    if taken_s is not None and not math.isfinite(taken_s):
        taken_s = None
    return DepthZero(pressure_pa, taken_s)


def save_zero(path: Path, zero: DepthZero) -> None:
    """Keep the depth zero (pressure and, when known, the wall-clock time it was taken)."""
    taken = "" if zero.taken_unix_s is None else f" {zero.taken_unix_s:.0f}"
    path.parent.mkdir(parents=True, exist_ok=True)
    replace_durably(path, f"{zero.pressure_pa:.1f}{taken}\n".encode())


def _read_kept(path: Path, parse: Callable[[str], T]) -> T | None:
    """A calibration kept in `path`; None if there is none; ValueError if unreadable."""
    try:
        text = path.read_text()
    except FileNotFoundError:
        return None
    except (OSError, UnicodeDecodeError) as err:
        raise ValueError(f"{path}: {err}") from err
    try:
        return parse(text)
    except ValueError as err:
        raise ValueError(f"{path}: {err}") from err


def read_compass(path: Path) -> CompassCal | None:
    """The compass calibration kept in `path`; None if there is none; ValueError if unreadable."""
    return _read_kept(path, CompassCal.from_json)


def read_motor_cal(path: Path) -> MotorCal | None:
    """The motor calibration kept in `path`; None if there is none; ValueError if unreadable."""
    return _read_kept(path, MotorCal.from_json)


def _keep(path: Path, text: str) -> None:
    """Replace `path` whole with text: a crash leaves the old content or the new."""
    path.parent.mkdir(parents=True, exist_ok=True)
    replace_durably(path, text.encode())


def save_motor_cal(path: Path, cal: MotorCal) -> None:
    """Keep the motor calibration (replaced whole: a crash leaves the old one or the new)."""
    _keep(path, cal.to_json())


def save_compass(path: Path, cal: CompassCal) -> None:
    """Keep the compass calibration (replaced whole: a crash leaves the old one or the new)."""
    _keep(path, cal.to_json())


def _collect_and_start(read_adc: Callable[[], int], start: Callable[[], None]) -> int:
    """One bus job: the finished conversion's result, then the next conversion started."""
    value = read_adc()
    start()
    return value


class ImuSensor:
    """BNO055: built in the worker (its init resets the chip and sleeps ~0.8 s)."""

    def __init__(self, cfg: Config, platform: Platform) -> None:
        self._cfg = cfg.sensors.imu
        self._platform = platform
        self.driver: BNO055Imu | None = None

    async def start(self) -> None:
        mode = "ndof" if self._cfg.heading_source == "fusion" else "amg"
        self.driver = await self._platform.worker.call(
            BNO055Imu, self._platform.i2c, self._cfg.address, mode, self._platform.bus_name
        )

    async def read(self) -> ImuReading:
        assert self.driver is not None, "start() first"
        return await self._platform.worker.call(self.driver.read)

    async def mode_ok(self) -> bool:
        assert self.driver is not None, "start() first"
        return await self._platform.worker.call(self.driver.mode_ok)

    async def reconfigure(self) -> None:
        """Set the chip up again (start() for one that did not answer at start-up)."""
        if self.driver is None:
            await self.start()
            return
        await self._platform.worker.call(self.driver.reconfigure)

    async def mag_calibrated(self) -> bool:
        """The chip's own magnetometer calibration is complete (level 3), for fusion headings."""
        assert self.driver is not None, "start() first"
        *_, mag = await self._platform.worker.call(self.driver.calibration_status)
        return mag == 3


class EnvSensor:
    """SHT31 hull temperature and humidity (water inside the hull raises the humidity)."""

    def __init__(self, cfg: Config, platform: Platform) -> None:
        self._cfg = cfg.sensors.env
        self._platform = platform
        self.driver: SHT31Env | None = None

    async def start(self) -> None:
        self.driver = await self._platform.worker.call(
            SHT31Env, self._platform.i2c, self._cfg.address, self._platform.bus_name
        )

    async def read(self) -> tuple[float, float]:
        """(temp_c, rh_pct): the command, the loop's wait for the measurement, the result."""
        assert self.driver is not None, "start() first"
        await self._platform.worker.call(self.driver.start)
        await asyncio.sleep(MEASURE_S)
        return await self._platform.worker.call(self.driver.collect)


class MotorOutput:
    """The 12 motors; the cap is enforced in the driver whatever asks.

    Once stop_all() has begun, set() does nothing: no late control tick can restart a motor.
    """

    def __init__(self, cfg: Config, platform: Platform) -> None:
        self._cfg = cfg.motors
        self._platform = platform
        self.bank: MotorBank | None = None
        self._stopping = False
        self._polarity_fix: tuple[int, ...] = (1,) * len(cfg.motors.wiring)

    def _polarities(self) -> list[int]:
        by_motor = {w.motor: w.polarity for w in self._cfg.wiring}
        return [by_motor[m] * fix for m, fix in enumerate(self._polarity_fix, start=1)]

    async def set_polarity_fix(self, fix: tuple[int, ...]) -> None:
        """Correct the config's wiring polarity of each motor (times fix[i], motor 1 first): the
        motor self-test's finding, applied in the driver so the allocator sees a normal motor."""
        self._polarity_fix = tuple(fix)
        if self.bank is not None:
            await self._platform.worker.call(self.bank.set_polarities, self._polarities())

    async def start(self) -> dict[int, str]:
        """Set up every HAT that answers and stop its motors; returns the missing ones
        (address -> why), whose motors could not be stopped."""
        polarity = dict(enumerate(self._polarities(), start=1))
        wiring = [
            MotorWiring(w.motor, w.hat_address, w.channel, polarity[w.motor])
            for w in self._cfg.wiring
        ]
        self.bank = await self._platform.worker.call(
            MotorBank,
            self._platform.i2c,
            wiring,
            self._cfg.cap,
            self._platform.bus_name,
            self._cfg.writer,
        )
        return dict(self.bank.missing)

    async def set(self, throttles: tuple[float, ...]) -> None:
        assert self.bank is not None, "start() first"
        if not self._stopping:
            await self._platform.worker.call(self.bank.set_throttles, throttles)

    async def stop_all(self) -> None:
        self._stopping = True
        if self.bank is not None:
            await self._platform.worker.call(self.bank.stop_all)

    def stop_now(self) -> None:
        """Stop every motor from the calling thread (the loop-stall watchdog), not the worker."""
        if self.bank is not None:
            self.bank.stop_all()

    async def check_hat(self, address: int, full: bool = True) -> str:
        """Health check of one HAT: "ok", "reinit" (it had lost its set-up, or failed a check
        before, and was set up again, the set-up's writes seen to take and read back whole) or
        raises HardwareError (it does not answer, takes no writes, or setting it up failed).
        full=False: MODE1 and one motor's inputs, unless they are wrong (MotorBank.hat_ok)."""
        assert self.bank is not None, "start() first"
        worker = self._platform.worker
        present = address not in self.bank.missing
        if present and await worker.call(self.bank.hat_ok, address, full):
            return "ok"
        if not await worker.call(self.bank.setup_hat, address, True):
            raise ActuatorWriteError(
                f"motor HAT (PCA9685) @{address:#04x}: set up again, but it takes no writes "
                "(stuck?)"
            )
        if not await worker.call(self.bank.hat_ok, address):
            raise ActuatorWriteError(
                f"motor HAT (PCA9685) @{address:#04x}: set up again, but it does not hold its "
                "registers (stuck?)"
            )
        return "reinit"

    @property
    def last_throttles(self) -> tuple[float, ...]:
        """What the motors were last told (NaN where a write failed), motor 1..12."""
        return self.bank.last_throttles if self.bank is not None else (math.nan,) * 12
