"""Virtual-time loop, vendor clock patch, wall-clock sleep guard (architecture.md section 4)."""

import asyncio
import dataclasses
import importlib
import signal
import sys
import threading
import time
import types
from collections.abc import Iterator
from pathlib import Path

import adafruit_bno055
import adafruit_bus_device.i2c_device
import adafruit_pca9685
import adafruit_sht31d
import pytest

from hw_sim import faults
from hw_sim.runner import SimRunError, run_scenario
from hw_sim.scenario import load_scenario
from hw_sim.vtime import (
    VirtualTimeLoop,
    WallClockSleepError,
    is_vendor_module,
    vendor_sleeps_on,
    wall_sleep,
)
from hw_sim.world import SimWorld


@pytest.fixture
def loop() -> Iterator[VirtualTimeLoop]:
    vloop = VirtualTimeLoop()
    yield vloop
    vloop.close()


def test_starts_at_zero(loop: VirtualTimeLoop) -> None:
    assert loop.time() == 0.0, f"want 0 s, got {loop.time()}"


def test_sleep_takes_no_wall_time_and_advances_exactly(loop: VirtualTimeLoop) -> None:
    async def nap() -> float:
        await asyncio.sleep(3600.0)
        return loop.time()

    wall_start = time.monotonic()
    woke_s = loop.run_until_complete(nap())
    wall_s = time.monotonic() - wall_start
    assert woke_s == 3600.0, f"want woken at 3600 s, got {woke_s}"
    assert loop.time() == 3600.0, f"want clock 3600 s, got {loop.time()}"
    assert wall_s < 2.0, f"want a virtual hour in well under 2 s of wall time, took {wall_s:.2f} s"


def test_many_ticks_accumulate(loop: VirtualTimeLoop) -> None:
    async def ticker() -> list[float]:
        stamps = []
        for _ in range(2000):
            await asyncio.sleep(0.05)
            stamps.append(loop.time())
        return stamps

    stamps = loop.run_until_complete(ticker())
    assert stamps[0] == pytest.approx(0.05, abs=1e-12), (
        f"want first tick at 0.05 s, got {stamps[0]}"
    )
    assert stamps[-1] == pytest.approx(100.0, abs=1e-9), (
        f"want 100 s after 2000 ticks, got {stamps[-1]}"
    )


def test_timers_fire_in_order(loop: VirtualTimeLoop) -> None:
    woke: list[tuple[str, float]] = []

    async def sleeper(name: str, delay_s: float) -> None:
        await asyncio.sleep(delay_s)
        woke.append((name, loop.time()))

    async def main() -> None:
        loop.call_later(2.5, lambda: woke.append(("callback", loop.time())))
        await asyncio.gather(sleeper("c", 3.0), sleeper("a", 1.0), sleeper("b", 2.0))

    loop.run_until_complete(main())
    want = [("a", 1.0), ("b", 2.0), ("callback", 2.5), ("c", 3.0)]
    assert woke == want, f"want {want}, got {woke}"


def test_advance_moves_the_clock(loop: VirtualTimeLoop) -> None:
    loop.advance(5.0)
    assert loop.time() == 5.0, f"want 5 s, got {loop.time()}"
    loop.advance(0.0)
    loop.advance(-1.0)
    assert loop.time() == 5.0, f"want zero/negative advances ignored, got {loop.time()}"

    async def nap() -> float:
        await asyncio.sleep(1.0)
        return loop.time()

    woke_s = loop.run_until_complete(nap())
    assert woke_s == 6.0, f"want a 1 s sleep after advance(5) to end at 6 s, got {woke_s}"


def test_advance_inside_a_task_stands_for_a_blocking_call(loop: VirtualTimeLoop) -> None:
    woke: list[float] = []

    async def waiter() -> None:
        await asyncio.sleep(1.0)
        woke.append(loop.time())

    async def blocker() -> None:
        loop.advance(2.0)  # a 2 s blocking call: the 1 s timer fires late, as on a real loop

    async def main() -> None:
        await asyncio.gather(waiter(), blocker())

    loop.run_until_complete(main())
    assert woke == [2.0], f"want the waiter woken at 2.0 s (late), got {woke}"


def test_vendor_sleeps_follow_the_loop_clock(loop: VirtualTimeLoop) -> None:
    real_time = adafruit_bno055.time
    assert real_time is time, "precondition: the vendor module uses the real time module"
    wall_start = time.monotonic()
    with vendor_sleeps_on(loop):
        adafruit_bno055.time.sleep(0.77)  # BNO055 reset wait (architecture.md 4)
        assert loop.time() == pytest.approx(0.77), f"want 0.77 s, got {loop.time()}"
        adafruit_sht31d.time.sleep(0.0155)
        adafruit_pca9685.time.sleep(0.005)
        assert loop.time() == pytest.approx(0.7905), f"want 0.7905 s, got {loop.time()}"
        assert adafruit_bno055.time.monotonic() == loop.time(), "want monotonic on the loop clock"
        assert adafruit_bno055.time.struct_time is time.struct_time, (
            "want other names passed through"
        )
    assert time.monotonic() - wall_start < 0.5, "want no real sleeping"
    for name, module in [
        ("adafruit_bno055", adafruit_bno055),
        ("adafruit_sht31d", adafruit_sht31d),
        ("adafruit_pca9685", adafruit_pca9685),
        ("adafruit_bus_device.i2c_device", adafruit_bus_device.i2c_device),
    ]:
        assert is_vendor_module(name), f"want {name} counted as vendor code"
        assert module.time is time, f"{name}: want the real time module restored, got {module.time}"


def test_blinka_from_time_import_sleep_follows_the_loop_clock(loop: VirtualTimeLoop) -> None:
    # Blinka's platform layer binds `from time import sleep`: the case a `time`-only patch missed.
    import adafruit_blinka.agnostic as agnostic

    assert agnostic.sleep is REAL["sleep"], "precondition: Blinka holds the real sleep"
    with vendor_sleeps_on(loop):
        agnostic.sleep(0.25)
        assert loop.time() == 0.25, f"want 0.25 s of virtual time, got {loop.time()}"
    assert agnostic.sleep is REAL["sleep"], f"want the real sleep restored, got {agnostic.sleep}"


def test_vendor_patch_restored_after_an_error(loop: VirtualTimeLoop) -> None:
    with pytest.raises(ValueError, match="boom"), vendor_sleeps_on(loop):
        raise ValueError("boom")
    assert adafruit_bno055.time is time, f"want time restored, got {adafruit_bno055.time}"
    assert_real_clock()


# A vendor module that imports the clock by name, every way it can.
FROM_TIME_DRIVER = """
import time as clock
from time import monotonic, monotonic_ns, perf_counter, sleep
from time import sleep as pause


def reset():
    sleep(0.65)
    pause(0.1)
    clock.sleep(0.05)
    return monotonic(), monotonic_ns(), perf_counter(), clock.monotonic()
"""

# Code outside the vendor list that sleeps on the wall clock: firmware must never do this.
WALL_SLEEPER = """
import time
from time import sleep


def settle():
    time.sleep(0.5)


def settle_by_name():
    sleep(0.5)
"""


@pytest.fixture
def tmp_modules(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Path]:
    """A folder on sys.path for modules written by a test; they are unloaded afterwards."""
    monkeypatch.syspath_prepend(str(tmp_path))
    before = set(sys.modules)
    yield tmp_path
    for name in set(sys.modules) - before:
        del sys.modules[name]


def write_module(folder: Path, name: str, source: str) -> None:
    (folder / f"{name}.py").write_text(source)
    importlib.invalidate_caches()


REAL = {
    name: getattr(time, name)
    for name in ("sleep", "monotonic", "monotonic_ns", "perf_counter", "time")
}


def assert_real_clock(module: types.ModuleType | None = None) -> None:
    for name, real in REAL.items():
        assert getattr(time, name) is real, f"want time.{name} restored, got {getattr(time, name)}"
    if module is None:
        return
    for key, value in vars(module).items():
        if callable(value) and getattr(value, "__name__", None) in REAL:
            assert value is REAL[value.__name__], f"{module.__name__}.{key}: want the real one"


def check_driver_on_the_loop_clock(loop: VirtualTimeLoop, module: types.ModuleType) -> None:
    wall_start = time.perf_counter()
    mono_s, mono_ns, perf_s, clock_mono_s = module.reset()
    assert time.perf_counter() - wall_start < 0.3, "want no wall-clock sleeping"
    want_s = 0.8
    assert loop.time() == pytest.approx(want_s), f"want the loop at {want_s} s, got {loop.time()}"
    got = (mono_s, mono_ns, perf_s, clock_mono_s)
    want = (loop.time(), round(loop.time() * 1e9), loop.time(), loop.time())
    assert got == want, (
        f"want monotonic, monotonic_ns, perf_counter, time.monotonic {want}, got {got}"
    )


def test_from_time_imports_follow_the_loop_clock(loop: VirtualTimeLoop, tmp_modules: Path) -> None:
    write_module(tmp_modules, "adafruit_fakechip", FROM_TIME_DRIVER)
    module = importlib.import_module("adafruit_fakechip")
    assert module.sleep is REAL["sleep"] and module.clock is time, "precondition: real clock"
    with vendor_sleeps_on(loop):
        check_driver_on_the_loop_clock(loop, module)
    assert module.clock is time, f"want the time module restored, got {module.clock}"
    assert module.pause is REAL["sleep"], f"want the aliased sleep restored, got {module.pause}"
    assert_real_clock(module)


def test_a_module_the_caller_names_follows_the_loop_clock(
    loop: VirtualTimeLoop, tmp_modules: Path
) -> None:
    write_module(tmp_modules, "lab_driver", FROM_TIME_DRIVER)
    module = importlib.import_module("lab_driver")
    with vendor_sleeps_on(loop, modules=["lab_driver"]):
        check_driver_on_the_loop_clock(loop, module)
    assert_real_clock(module)


@pytest.mark.parametrize("name", ["adafruit_lazychip", "lazy_driver"])
def test_a_module_imported_inside_the_block_follows_the_loop_clock(
    loop: VirtualTimeLoop, tmp_modules: Path, name: str
) -> None:
    write_module(tmp_modules, name, FROM_TIME_DRIVER)
    assert name not in sys.modules
    with vendor_sleeps_on(loop, modules=["lazy_driver"]):
        module = importlib.import_module(name)  # a driver imported lazily, mid-run
        check_driver_on_the_loop_clock(loop, module)
        spec = module.__spec__
        assert spec is not None and module.__loader__ is spec.loader, "want one loader"
        assert type(module.__loader__).__module__ != "hw_sim.vtime", (
            f"want the module left with its real loader, got {module.__loader__}"
        )
    assert module.clock is time and module.pause is REAL["sleep"], "want the real clock back"
    assert_real_clock(module)
    assert not any(type(f).__module__ == "hw_sim.vtime" for f in sys.meta_path), (
        f"want the import hook removed, got {sys.meta_path}"
    )


def test_a_wall_clock_sleep_fails_the_block_naming_the_caller(
    loop: VirtualTimeLoop, tmp_modules: Path
) -> None:
    write_module(tmp_modules, "wall_sleeper", WALL_SLEEPER)
    module = importlib.import_module("wall_sleeper")
    caught: list[BaseException] = []

    async def tick() -> None:
        for settle in (module.settle, module.settle_by_name):
            try:
                settle()
            except OSError:  # a sensor driver's guard around a bus transaction: lets it through
                raise AssertionError("want an error that is not an OSError") from None
            except Exception as err:  # noqa: BLE001 - what a careless driver does: swallowed
                caught.append(err)

    wall_start = time.perf_counter()
    with pytest.raises(WallClockSleepError) as info, vendor_sleeps_on(loop):
        loop.run_until_complete(tick())
    assert time.perf_counter() - wall_start < 0.3, "want the sleep refused, not slept"
    assert [type(err) for err in caught] == [WallClockSleepError] * 2, caught
    message = str(info.value)
    want = [
        "time.sleep(0.5)",
        "wall_sleeper:settle ",
        f"{tmp_modules / 'wall_sleeper.py'}:7",
        "test_vtime.py",  # the stack
        "1 more wall-clock sleeps",
    ]
    missing = [part for part in want if part not in message]
    assert not missing, f"want {missing} in the message, got:\n{message}"
    assert "wall_sleeper:settle_by_name" in str(caught[1]), f"got {caught[1]}"
    assert module.sleep is REAL["sleep"], f"want the real sleep restored, got {module.sleep}"
    assert_real_clock(module)


def test_a_wall_clock_sleep_in_a_module_imported_inside_the_block_fails_it(
    loop: VirtualTimeLoop, tmp_modules: Path
) -> None:
    write_module(tmp_modules, "late_sleeper", WALL_SLEEPER)
    with pytest.raises(WallClockSleepError, match=r"late_sleeper:settle_by_name "):
        with vendor_sleeps_on(loop):
            module = importlib.import_module("late_sleeper")  # binds the guarded sleep
            module.settle_by_name()
    assert module.sleep is REAL["sleep"], f"want the real sleep bound after, got {module.sleep}"
    assert_real_clock(module)


def nap_on_the_wall_clock() -> None:
    time.sleep(0)


def test_only_the_loop_thread_is_refused_and_wall_sleep_passes(loop: VirtualTimeLoop) -> None:
    other_thread: list[BaseException | None] = []

    def in_a_thread() -> None:
        try:
            nap_on_the_wall_clock()
            other_thread.append(None)
        except BaseException as err:  # noqa: BLE001 - reported below
            other_thread.append(err)

    with vendor_sleeps_on(loop):
        start_s = REAL["monotonic"]()
        wall_sleep(0.01)  # deliberate, on the loop's thread: really blocks, no error
        assert REAL["monotonic"]() - start_s >= 0.01
        worker = threading.Thread(target=in_a_thread)
        worker.start()
        worker.join()
    assert other_thread == [None], f"want a thread of its own left to sleep, got {other_thread}"
    caller = f"{__name__}:nap_on_the_wall_clock"
    with pytest.raises(WallClockSleepError, match=rf"{caller} "), vendor_sleeps_on(loop):
        nap_on_the_wall_clock()


def test_the_hang_fault_blocks_through_wall_sleep() -> None:
    assert faults.wall_sleep is wall_sleep, "the hang fault must not call time.sleep itself"


def test_no_guard_on_a_wall_clock_loop() -> None:
    wall_loop = asyncio.new_event_loop()
    try:
        with vendor_sleeps_on(wall_loop):
            assert time.sleep is REAL["sleep"], "want time.sleep untouched in a realtime run"
            nap_on_the_wall_clock()
            assert adafruit_bno055.time.monotonic() == pytest.approx(wall_loop.time(), abs=0.1)
    finally:
        wall_loop.close()
    assert_real_clock()


def test_one_block_at_a_time(loop: VirtualTimeLoop) -> None:
    with vendor_sleeps_on(loop):
        with pytest.raises(RuntimeError, match="already active"), vendor_sleeps_on(loop):
            pass
        assert adafruit_bno055.time is not time, "want the outer block still in place"
    assert adafruit_bno055.time is time
    assert_real_clock()


def test_a_simulated_run_that_sleeps_on_the_wall_clock_fails(tmp_path: Path) -> None:
    def wall_sleeping_sht31(world: SimWorld) -> None:
        measure = world.env_chip.i2c_read

        def i2c_read(n: int) -> bytes:
            time.sleep(0.5)  # as a driver that waits for a conversion on the wall clock
            return measure(n)

        world.env_chip.i2c_read = i2c_read  # type: ignore[method-assign]

    scn = dataclasses.replace(load_scenario("idle"), duration_s=5.0)
    wall_start = time.perf_counter()
    with pytest.raises(SimRunError) as info:
        run_scenario(scn, log_dir=tmp_path, prepare_world=wall_sleeping_sht31)
    message = str(info.value)
    assert "wall_sleeping_sht31.<locals>.i2c_read" in message and "time.sleep(0.5)" in message, (
        f"want the caller named, got:\n{message}"
    )
    assert time.perf_counter() - wall_start < 10.0, "want the sleeps refused, not slept"
    assert_real_clock()


class _Hung(Exception):
    pass


def test_idle_loop_raises_instead_of_hanging(loop: VirtualTimeLoop) -> None:
    def on_alarm(signum: int, frame: object) -> None:
        raise _Hung

    # Only a guard so a regression fails instead of hanging the suite; never fires when correct.
    previous = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, 5.0)
    try:
        never = loop.create_future()
        with pytest.raises(RuntimeError, match="nothing is scheduled"):
            loop.run_until_complete(never)
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, previous)
    assert loop.time() == 0.0, f"want the clock untouched, got {loop.time()}"
