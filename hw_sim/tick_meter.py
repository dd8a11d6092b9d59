"""What the firmware costs per control tick in a simulated run, the simulator's own time taken out.

Firmware time is wall time (perf_counter) in the steps of the firmware's asyncio tasks: every
task whose coroutine is defined in a zodiaq_fw module (the daemon's tick, sensor, health and link
tasks; not zodiaq_fw.tools, the operator's side), timed from each resumption to the next
suspension. It includes what the firmware calls that runs on the robot too: the Adafruit drivers
(adafruit_*), asyncio's own code inside those steps, formatting and writing the logs (fsync
included: it blocks the loop on the robot as well).

Taken out of it, when called from within those steps: the simulated I2C bus's public methods but
its lock (the transfers: the chips, and the physics stepped before each access; on the robot that
is the kernel and the wire), the true state for the log (platform.truth), the run's recorder (a
tick observer), the simulated modem's byte stream, and the simulated camera's methods and disk
(on the robot, picamera2's threads and the camera's worker thread; here, rendering the pool).
Not counted at all: the event loop's scheduling between steps, and firmware callbacks scheduled
outside tasks (the modem driver's stream polling, a few per second). The meter's wrappers leave a
fraction of a microsecond per wrapped call in the firmware's figure, and cost the run's wall time
a few per cent.

The simulated bus worker's own mechanics (hw_sim/bus_worker.py: its lock, the held clock, the
wait for wire time) are the simulator's too; the job it runs (the driver's call) is firmware. On
the robot that round trip is a hop to the bus thread (zodiaq_fw/hal.py ThreadBusWorker), whose
cost to the loop is not the simulator's: it is counted as thread hops (calls through
platform.worker), and the benchmark measures what one costs on this machine.

The file worker (platform.file_worker: telemetry flushes, state files) is a thread of its own on
the robot, so the loop does not wait on the card: its jobs are counted as thread hops and their
time is kept apart (file_s), not in the firmware's figure.

Ticks are calls of the tick observer (every control tick of every metered daemon).
"""

from __future__ import annotations

import asyncio
import functools
import inspect
from collections.abc import Callable, Coroutine, Generator
from time import perf_counter
from typing import Any, TypeVar

from zodiaq_fw.hal import BusWorker, Platform

T = TypeVar("T")

_FIRMWARE_PACKAGE = "zodiaq_fw."
_OPERATOR_PACKAGE = "zodiaq_fw.tools."  # the surface console and its client: not on the robot
_STREAM_METHODS = ("write", "read_available", "set_listener")  # drivers/nanomodem.py ByteStream
# zodiaq_fw/camera.py CameraBackend: on the robot picamera2's own threads and the camera's worker
# thread do this work, not the event loop; here the simulated camera renders the pool in them.
_CAMERA_METHODS = ("open", "start_segment", "stop_segment", "frames", "capture_still", "close")
# busio's lock, taken around every transfer: Blinka's on the robot, a flag here; left in the
# firmware's time (timing it would cost more than it does).
_BUS_LOCK_METHODS = ("try_lock", "unlock")


def is_firmware(coro: object) -> bool:
    """A coroutine defined in the robot's firmware (zodiaq_fw, the operator's tools excepted)."""
    frame = getattr(coro, "cr_frame", None)
    module = "" if frame is None else str(frame.f_globals.get("__name__", ""))
    return module.startswith(_FIRMWARE_PACKAGE) and not module.startswith(_OPERATOR_PACKAGE)


class _TimedCoroutine(Coroutine[Any, Any, Any]):
    """A task's coroutine whose every step (send or throw) is timed as firmware."""

    def __init__(self, inner: Coroutine[Any, Any, Any], meter: TickMeter) -> None:
        self._inner = inner
        self._meter = meter
        self.in_worker = False  # inside the simulated bus worker's call: its steps are simulator
        self.__qualname__ = getattr(inner, "__qualname__", type(inner).__qualname__)

    def send(self, value: Any) -> Any:
        return self._meter._step(self, self._inner.send, value)

    def throw(self, *exc: Any) -> Any:
        return self._meter._step(self, self._inner.throw, *exc)

    def close(self) -> None:
        self._inner.close()

    def __await__(self) -> Generator[Any, None, Any]:
        return self._inner.__await__()


class _MeteredWorker:
    """A platform worker wrapped by the meter."""

    def __init__(self, inner: BusWorker, meter: TickMeter) -> None:
        self._inner = inner
        self._meter = meter

    def close(self) -> None:
        self._inner.close()


class _CountingWorker(_MeteredWorker):
    """platform.worker, counting the calls through it (thread hops on the robot) and timing its
    own mechanics as the simulator's, the job it runs as firmware."""

    async def call(self, fn: Callable[..., T], *args: Any) -> T:
        meter = self._meter
        meter.hops += 1
        task = asyncio.current_task()
        timed = task.get_coro() if task is not None else None
        if not isinstance(timed, _TimedCoroutine):  # not a firmware task: nothing to time
            return await self._inner.call(fn, *args)

        def job(*job_args: Any) -> T:
            meter._close_simulator()
            try:
                return fn(*job_args)
            finally:
                meter._open_simulator()

        timed.in_worker = True
        meter._open_simulator()
        try:
            return await self._inner.call(job, *args)
        finally:
            meter._close_simulator()
            timed.in_worker = False


class _FileThread(_MeteredWorker):
    """platform.file_worker: its calls counted as thread hops, its jobs' time as file_s."""

    async def call(self, fn: Callable[..., T], *args: Any) -> T:
        meter = self._meter
        meter.hops += 1

        def job(*job_args: Any) -> T:
            start = perf_counter()
            try:
                return fn(*job_args)
            finally:
                meter.file_s += perf_counter() - start

        return await self._inner.call(meter.simulator(job), *args)


class TickMeter:
    """Accumulates firmware time, simulator time within it, ticks and thread hops of one run."""

    def __init__(self) -> None:
        self.step_s = 0.0  # in firmware task steps, simulator calls included
        self.simulator_s = 0.0  # in simulator calls made from those steps
        self.ticks = 0
        self.hops = 0
        self.file_s = 0.0  # in the file worker's jobs (off the loop on the robot)
        self._in_firmware = False
        self._in_simulator = False
        self._simulator_since: float | None = None  # an open simulator stretch of a step

    @property
    def firmware_us_per_tick(self) -> float:
        return 1e6 * (self.step_s - self.simulator_s) / self.ticks if self.ticks else 0.0

    @property
    def hops_per_tick(self) -> float:
        return self.hops / self.ticks if self.ticks else 0.0

    def attach(self, loop: asyncio.AbstractEventLoop, bus: Any, platform: Platform) -> None:
        """Meter the firmware tasks created on loop from now on, running on platform over bus.

        Call before the daemon is built (its sensors keep platform.worker from construction).
        """
        loop.set_task_factory(self._task_factory)
        for name, _ in inspect.getmembers(type(bus), inspect.isfunction):
            if not name.startswith("_") and name not in _BUS_LOCK_METHODS:
                setattr(bus, name, self.simulator(getattr(bus, name)))
        platform.worker = _CountingWorker(platform.worker, self)
        platform.file_worker = _FileThread(platform.file_worker, self)
        if platform.truth is not None:
            platform.truth = self.simulator(platform.truth)
        if platform.camera is not None:
            for name in _CAMERA_METHODS:
                setattr(platform.camera, name, self.simulator(getattr(platform.camera, name)))
        platform.disk_free = self.simulator(platform.disk_free)
        port = platform.modem_port
        if port is not None and not isinstance(port, str):
            for name in _STREAM_METHODS:
                setattr(port, name, self.simulator(getattr(port, name)))

    def tick_observer(self, observer: Callable[[T], None]) -> Callable[[T], None]:
        """observer (the run's recorder), counting ticks and timed as the simulator's."""
        timed = self.simulator(observer)

        def observe(row: T) -> None:
            self.ticks += 1
            timed(row)

        return observe

    def simulator(self, fn: Callable[..., T]) -> Callable[..., T]:
        """fn, its time taken out of the firmware's when a firmware step calls it."""

        @functools.wraps(fn)
        def timed(*args: Any, **kwargs: Any) -> T:
            if not self._in_firmware or self._in_simulator:
                return fn(*args, **kwargs)
            self._in_simulator = True
            start = perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self.simulator_s += perf_counter() - start
                self._in_simulator = False

        return timed

    def _task_factory(
        self, loop: asyncio.AbstractEventLoop, coro: Any, **kwargs: Any
    ) -> asyncio.Task[Any]:
        if is_firmware(coro):
            coro = _TimedCoroutine(coro, self)
        return asyncio.Task(coro, loop=loop, **kwargs)

    def _step(self, coro: _TimedCoroutine, resume: Callable[..., T], *args: Any) -> T:
        # Steps never nest (the loop runs one at a time), so a flag is enough.
        self._in_firmware = True
        start = perf_counter()
        if coro.in_worker:  # resumed inside the simulated bus worker
            self._open_simulator()
        try:
            return resume(*args)
        finally:
            self._close_simulator()
            self.step_s += perf_counter() - start
            self._in_firmware = False

    def _open_simulator(self) -> None:
        """From now until _close_simulator, the step's time is the simulator's."""
        if self._in_firmware and self._simulator_since is None:
            self._in_simulator = True
            self._simulator_since = perf_counter()

    def _close_simulator(self) -> None:
        if self._simulator_since is not None:
            self.simulator_s += perf_counter() - self._simulator_since
            self._simulator_since = None
            self._in_simulator = False
