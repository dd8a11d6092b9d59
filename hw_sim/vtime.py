"""Simulated time: an asyncio loop whose clock jumps to the next timer when nothing is ready.

The idea of the `looptime` package in a few lines: the selector polls without blocking, and when
no file descriptor is ready it advances the virtual clock by the timeout the loop asked to sleep.
Runs are then as fast as the CPU allows and deterministic.

Vendor code reads the loop's clock inside `vendor_sleeps_on` (only in the simulator, never in the
daemon): Adafruit's CircuitPython libraries (`adafruit_*`), Blinka's CircuitPython core modules
(`board`, `busio`, `digitalio`, ...) and any module the caller names. In each, every module global
that is the `time` module or one of its clock functions (`sleep`, `monotonic`, `monotonic_ns`,
`perf_counter`, `perf_counter_ns`, `time`, `time_ns`), however it was imported (`import time`,
`from time import sleep as pause`), is swapped for a stand-in on the loop's clock; a sleep then
moves the virtual clock as if the call had blocked that long (BNO055 init ~0.77 s, SHT31
measurement 15.5 ms, PCA9685 restart 5 ms). Vendor modules imported inside the block are swapped
as each finishes loading (a meta path finder). On exit every swap is undone.

The `time` module itself keeps its clocks: the event loop's clock and the firmware's loop-stall
watchdog (a thread on the wall clock, zodiaq_fw/watchdog.py) need the real ones. Only in a run on
a VirtualTimeLoop, `time.sleep` and every other module global bound to it become a guard: on the
thread running the loop, a sleep on the wall clock raises WallClockSleepError naming the caller
and fails the run on exit, even if the caller swallowed the error; on any other thread it sleeps
as before. The simulator's deliberate wall-clock blocking calls wall_sleep instead. References
the guard cannot see (closures, default arguments, class attributes, C code) are not covered.
"""

from __future__ import annotations

import asyncio
import importlib.abc
import selectors
import sys
import threading
import time as _real_time
import traceback
import types
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from importlib.machinery import ModuleSpec
from typing import Any


class _VirtualSelector(selectors.BaseSelector):
    """Wraps a real selector; a blocking select becomes a jump of the virtual clock."""

    def __init__(self, loop_clock: VirtualClock) -> None:
        self._inner = selectors.DefaultSelector()
        self._clock = loop_clock

    def register(self, fileobj: Any, events: int, data: Any = None) -> selectors.SelectorKey:
        return self._inner.register(fileobj, events, data)

    def unregister(self, fileobj: Any) -> selectors.SelectorKey:
        return self._inner.unregister(fileobj)

    def modify(self, fileobj: Any, events: int, data: Any = None) -> selectors.SelectorKey:
        return self._inner.modify(fileobj, events, data)

    def select(self, timeout: float | None = None) -> list[tuple[selectors.SelectorKey, int]]:
        ready = self._inner.select(0)
        if ready or timeout == 0:
            return ready
        if timeout is None:
            raise RuntimeError("virtual time: nothing is scheduled and nothing can wake the loop")
        self._clock.now_s += timeout
        return []

    def get_map(self) -> Mapping[Any, selectors.SelectorKey]:
        return self._inner.get_map()

    def close(self) -> None:
        self._inner.close()


class VirtualClock:
    """The simulated time, seconds since the start of the run."""

    def __init__(self) -> None:
        self.now_s = 0.0


class VirtualTimeLoop(asyncio.SelectorEventLoop):
    """Event loop on simulated time. `advance(dt_s)` stands for a blocking call of that length.

    Inside `hold()`, blocking time is one job's, not the loop's: the bus worker runs a job
    inline, its transactions and vendor sleeps advance a held clock that `time()` adds, and the
    worker then awaits the held time, as the robot's event loop awaits its bus thread.
    """

    def __init__(self) -> None:
        self.clock = VirtualClock()
        self._held_s: float | None = None  # seconds held by the job running inline, if any
        super().__init__(selector=_VirtualSelector(self.clock))

    def time(self) -> float:
        return self.clock.now_s if self._held_s is None else self.clock.now_s + self._held_s

    def advance(self, dt_s: float) -> None:
        if dt_s <= 0.0:
            return
        if self._held_s is None:
            self.clock.now_s += dt_s
        else:
            self._held_s += dt_s

    def advance_held(self, dt_s: float) -> None:
        """Time a job inside hold() spends (bus wire time); outside a hold, nothing."""
        if self._held_s is not None and dt_s > 0.0:
            self._held_s += dt_s

    @contextmanager
    def hold(self) -> Iterator[Callable[[], float]]:
        """Run a blocking job inline on its own clock; yields a function: seconds held so far."""
        if self._held_s is not None:
            raise RuntimeError("virtual time: hold() inside hold()")
        self._held_s = 0.0
        try:
            yield lambda: self._held_s or 0.0
        finally:
            self._held_s = None


_CLOCK_NAMES = (
    "sleep",
    "monotonic",
    "monotonic_ns",
    "perf_counter",
    "perf_counter_ns",
    "time",
    "time_ns",
)
# The real functions, in a dict rather than module globals, so no sweep ever swaps them.
_WALL: dict[str, Callable[..., Any]] = {name: getattr(_real_time, name) for name in _CLOCK_NAMES}


class _LoopTime:
    """Stand-in for the `time` module inside vendor code: its clocks are the loop's."""

    def __init__(self, loop: asyncio.AbstractEventLoop) -> None:
        self._loop = loop
        # Bound once, so a swapped-in function is known again by identity when swapping back.
        self.functions: dict[str, Callable[..., Any]] = {
            name: getattr(self, name) for name in _CLOCK_NAMES
        }

    def sleep(self, seconds: float) -> None:
        if isinstance(self._loop, VirtualTimeLoop):
            self._loop.advance(seconds)
        else:
            _WALL["sleep"](seconds)

    def monotonic(self) -> float:
        return self._loop.time()

    def monotonic_ns(self) -> int:
        return round(self._loop.time() * 1e9)

    def perf_counter(self) -> float:
        return self._loop.time()

    def perf_counter_ns(self) -> int:
        return round(self._loop.time() * 1e9)

    def time(self) -> float:
        return self._loop.time()

    def time_ns(self) -> int:
        return round(self._loop.time() * 1e9)

    def __getattr__(self, name: str) -> Any:
        return getattr(_real_time, name)


# Adafruit's CircuitPython libraries are the top-level packages named adafruit_*; Blinka installs
# CircuitPython's core modules as top-level modules of their own (its RECORD), and PureIO is
# Adafruit's too.
VENDOR_PREFIX = "adafruit_"
BLINKA_MODULES = frozenset(
    {
        "Adafruit_PureIO",
        "analogio",
        "bitbangio",
        "board",
        "busio",
        "digitalio",
        "keypad",
        "microcontroller",
        "micropython",
        "neopixel_write",
        "onewireio",
        "pulseio",
        "pwmio",
        "rainbowio",
        "usb_hid",
    }
)


def wall_sleep(seconds: float) -> None:
    """Block for seconds of WALL time, on purpose, even in a simulated run (no guard).

    For the simulator's own deliberate blocking, e.g. the `hang` fault: a chip holding SCL low
    blocks its caller, the loop itself, so only the wall-clock watchdog can notice. A function of
    its own, so the sweeps, which swap the real time.sleep by identity, leave it alone.
    """
    _WALL["sleep"](seconds)


_KEPT_VIOLATIONS = 10  # messages kept per run; the rest are counted
_STACK_FRAMES = 8  # innermost frames quoted in a message


def is_vendor_module(name: str, extra: Iterable[str] = ()) -> bool:
    """True for a module whose clock vendor_sleeps_on swaps: vendor code, or named in `extra`."""
    top = name.partition(".")[0]
    if top.startswith(VENDOR_PREFIX) or top in BLINKA_MODULES:
        return True
    return any(name == named or name.startswith(named + ".") for named in extra)


class WallClockSleepError(RuntimeError):
    """Code slept on the wall clock in a simulated run (message: how long, who, where).

    Not an OSError, so a driver's `except OSError` around a bus transaction lets it through; and
    since the guard records it, vendor_sleeps_on raises it again on exit if anything swallowed it.
    """


class _SleepGuard:
    """Records and refuses wall-clock sleeps on one thread (the loop's) during a simulated run."""

    def __init__(self, thread_id: int) -> None:
        self.thread_id = thread_id
        self.violations: list[str] = []
        self.count = 0

    def check(self, frame: types.FrameType, seconds: object) -> None:
        caller = f"{frame.f_globals.get('__name__', '?')}:{frame.f_code.co_qualname}"
        stack = "".join(traceback.format_list(traceback.extract_stack(frame, _STACK_FRAMES)))
        message = (
            f"wall-clock sleep in a simulated run: time.sleep({seconds!r}) called by {caller} "
            f"({frame.f_code.co_filename}:{frame.f_lineno}) on the event loop's thread. Virtual "
            "time does not cover it: name the module to vendor_sleeps_on, or take time from the "
            f"loop.\nStack, innermost last:\n{stack}"
        )
        self.count += 1
        if len(self.violations) < _KEPT_VIOLATIONS:
            self.violations.append(message)
        raise WallClockSleepError(message)

    def report(self) -> str:
        more = self.count - 1
        return self.violations[0] + (f"({more} more wall-clock sleeps in this run)" if more else "")


_active: _VendorClock | None = None  # at most one block at a time, process-wide


def _guarded_sleep(seconds: float) -> None:
    """`time.sleep` during a simulated run: refused on the loop's thread (module docstring)."""
    clock = _active
    guard = None if clock is None else clock.guard
    if guard is not None and guard.thread_id == threading.get_ident():
        guard.check(sys._getframe(1), seconds)
    _WALL["sleep"](seconds)


class _VendorClock:
    """The swaps of one vendor_sleeps_on block, and how to undo them."""

    def __init__(self, loop: asyncio.AbstractEventLoop, extra: Sequence[str]) -> None:
        self.stand_in = _LoopTime(loop)
        self.extra = extra
        virtual = isinstance(loop, VirtualTimeLoop)
        self.guard = _SleepGuard(threading.get_ident()) if virtual else None
        self.late_imports = _LateImports(self)
        self._swaps: list[tuple[dict[str, Any], str, object, object]] = []
        # id of each object this block swaps in -> the real thing it stands for
        self._real_of: dict[int, object] = {
            id(self.stand_in): _real_time,
            id(_guarded_sleep): _WALL["sleep"],
        }
        self._real_of.update({id(fn): _WALL[name] for name, fn in self.stand_in.functions.items()})
        # id of a real object (or of a guarded sleep bound in a late import) -> its stand-in
        self._vendor_swap: dict[int, object] = {
            id(_real_time): self.stand_in,
            id(_guarded_sleep): self.stand_in.functions["sleep"],
        }
        self._vendor_swap.update(
            {id(_WALL[name]): fn for name, fn in self.stand_in.functions.items()}
        )

    def install(self) -> None:
        for name, module in list(sys.modules.items()):
            self.swap_in(name, module)
        sys.meta_path.insert(0, self.late_imports)

    def swap_in(self, name: str, module: object) -> None:
        """Swap the clock in one module: vendor code to the loop's, the rest to the guard."""
        if not isinstance(module, types.ModuleType) or vars(module) is globals():
            return
        namespace = vars(module)
        if is_vendor_module(name, self.extra):
            table = self._vendor_swap
        elif self.guard is not None:
            table = {id(_WALL["sleep"]): _guarded_sleep}
        else:
            return
        for key, value in list(namespace.items()):
            new = table.get(id(value))
            if new is not None:
                self._swaps.append((namespace, key, value, new))
                namespace[key] = new

    def uninstall(self) -> None:
        """Undo every swap, and swap back what modules imported in the block bound to."""
        if self.late_imports in sys.meta_path:
            sys.meta_path.remove(self.late_imports)
        for namespace, key, old, new in reversed(self._swaps):
            if namespace.get(key) is new:
                namespace[key] = old
        for module in list(sys.modules.values()):
            if not isinstance(module, types.ModuleType) or vars(module) is globals():
                continue  # this module's own _guarded_sleep stays
            namespace = vars(module)
            for key, value in list(namespace.items()):
                real = self._real_of.get(id(value))
                if real is not None:
                    namespace[key] = real


class _LateImports(importlib.abc.MetaPathFinder):
    """Finds vendor modules with the other finders; swaps their clock once each has loaded."""

    def __init__(self, clock: _VendorClock) -> None:
        self._clock = clock

    def find_spec(
        self,
        fullname: str,
        path: Sequence[str] | None,
        target: types.ModuleType | None = None,
    ) -> ModuleSpec | None:
        if not is_vendor_module(fullname, self._clock.extra):
            return None
        for finder in sys.meta_path:
            find = getattr(finder, "find_spec", None)
            if finder is self or find is None:
                continue
            spec: ModuleSpec | None = find(fullname, path, target)
            if spec is not None:
                break
        else:
            return None
        if spec.loader is not None and hasattr(spec.loader, "exec_module"):
            spec.loader = _SwapAfterExec(spec.loader, self._clock)
        return spec


class _SwapAfterExec(importlib.abc.Loader):
    """A loader that lets the real one load a vendor module, then swaps the module's clock."""

    def __init__(self, inner: Any, clock: _VendorClock) -> None:
        self._inner = inner
        self._clock = clock

    def create_module(self, spec: ModuleSpec) -> types.ModuleType | None:
        module: types.ModuleType | None = self._inner.create_module(spec)
        return module

    def exec_module(self, module: types.ModuleType) -> None:
        # The module is left with its real loader, as if this one had never been there.
        if module.__spec__ is not None and module.__spec__.loader is self:
            module.__spec__.loader = self._inner
        if getattr(module, "__loader__", None) is self:
            module.__loader__ = self._inner
        self._inner.exec_module(module)
        if _active is self._clock:
            self._clock.swap_in(module.__name__, module)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.__dict__["_inner"], name)


@contextmanager
def vendor_sleeps_on(
    loop: asyncio.AbstractEventLoop,
    modules: Iterable[str] = (),
) -> Iterator[None]:
    """Within the block, vendor code and `modules` (with submodules) run on the loop's clock.

    Enter it on the thread that runs the loop. On a VirtualTimeLoop the block also guards against
    wall-clock sleeps on that thread (module docstring): if any happened, the block raises
    WallClockSleepError on exit (chained to the block's own exception, if it raised one), with
    the first one's message. Deliberate wall-clock blocking calls wall_sleep.
    """
    global _active
    if _active is not None:
        raise RuntimeError("vendor_sleeps_on: already active; one simulated run at a time")
    clock = _VendorClock(loop, tuple(modules))
    _active = clock
    try:
        clock.install()
        yield
    except Exception as err:
        guard = clock.guard
        if guard is None or not guard.count:
            raise
        if isinstance(err, WallClockSleepError) and guard.count == 1:
            raise
        raise WallClockSleepError(guard.report()) from err
    finally:
        _active = None
        clock.uninstall()
    if clock.guard is not None and clock.guard.count:
        raise WallClockSleepError(clock.guard.report())
