"""Fault injection: simulated parts that misbehave on the wire, as broken hardware does.

The firmware never reads a fault flag: a faulty chip NACKs, answers stale or random bytes, or drops
off the bus, and a faulty modem answers ``E``, goes quiet, garbles its output or vanishes as a
serial device. Faults are windows of simulated time (event loop seconds) checked lazily at each
transaction; state changes at a window's edges (power loss, freezing) are applied before the first
transaction after the edge, and by SimWorld.step at the edge's own time, so the plant sees a
HAT's outputs go off exactly when it lost power. Windows may overlap; once all are over a part
behaves normally again (after ``gone``/``reset`` from its power-on state).

I2C chips (SimMS5837, SimBNO055, SimSHT31, SimPCA9685), per kind, over [start_s, start_s + d):
- ``nack``: every transaction is NACKed (OSError EREMOTEIO, errno 121, as i2c-bcm2835 reports).
  The chip keeps its state: a PCA9685 keeps driving its outputs.
- ``stuck``: the chip ACKs but its data are frozen (``chip.frozen``): an MS5837 conversion returns
  the chip's last D1 (pressure) or D2 (temperature) counts; the BNO055 data registers 0x08..0x35
  stop updating; an SHT31 measurement returns the bytes of its last measurement (valid CRC); a
  PCA9685 ACKs writes but keeps its registers and outputs, and reads return those registers.
  Timing rules (conversion times, read-once results) still hold.
- ``garbage``: reads return random bytes, per read message 1/8 all 0x00 (SDA held low), 1/8 all
  0xFF (SDA released) and otherwise uniform, from the Generator given; the chip still sees the
  read (a result read once is gone). Writes are ACKed and applied unchanged: the fault is on the
  chip's output path only.
- ``gone``: power lost: at start_s the chip's state is lost (a PCA9685's outputs go off, its
  motors coast); no ACK on its address for d, then it powers up in its power-on state and NACKs
  for its boot time (``BOOT_TIME_S``) more.
- ``reset``: brown-out: at start_s the chip is in its power-on state (MS5837: conversion lost,
  PROM intact; BNO055: CONFIG mode, page 0, calibration lost; SHT31: status "reset detected";
  PCA9685: MODE1 0x11 sleeping, all channels full off, PRE_SCALE 0x1E, motors coasting until
  re-initialised), NACKing for max(d, BOOT_TIME_S).
- ``hang``: the chip holds SCL low (clock stretching gone wrong, as the BNO055 does on a Pi):
  the first transaction in the window blocks its caller for d seconds of WALL time, then
  completes. On the robot that is the bus worker thread stuck in an ioctl; in the simulator the
  bus runs inline, so the event loop itself stops, and virtual time with it: only a watchdog on
  the wall clock can notice.

The modem (SimNanomodem, hw_sim/modem.py) has its own semantics for the same kinds, documented
there.
"""

from __future__ import annotations

import errno
import heapq
import itertools
import math
import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Literal, Protocol, cast, get_args

import numpy as np

from hw_sim.i2c_bus import SimI2CDevice
from hw_sim.vtime import wall_sleep

FaultKind = Literal["nack", "stuck", "garbage", "gone", "reset", "hang"]
FAULT_KINDS: tuple[str, ...] = get_args(FaultKind)
_EREMOTEIO_TEXT = os.strerror(errno.EREMOTEIO)
_STUCK_BUS_P = 1.0 / 8.0  # probability of an all-0x00 read, and of an all-0xFF read, in garbage


@dataclass(frozen=True)
class Fault:
    """One fault window, [start_s, end_s) in event loop seconds."""

    kind: FaultKind
    start_s: float
    end_s: float

    @property
    def duration_s(self) -> float:
        """end_s - start_s, s."""
        return self.end_s - self.start_s

    def active(self, now_s: float) -> bool:
        """True on [start_s, end_s)."""
        return self.start_s <= now_s < self.end_s


def make_fault(kind: str, start_s: float, duration_s: float) -> Fault:
    """A validated Fault; ValueError for an unknown kind or a time that is not a finite number."""
    if kind not in FAULT_KINDS:
        raise ValueError(f"fault kind {kind!r} is not one of {', '.join(FAULT_KINDS)}")
    start, duration = float(start_s), float(duration_s)
    if not (math.isfinite(start) and math.isfinite(duration) and duration >= 0.0):
        raise ValueError(
            f"fault {kind}: start {start_s!r} s, duration {duration_s!r} s must be finite "
            "with a duration >= 0"
        )
    return Fault(cast(FaultKind, kind), start, start + duration)


class FaultTimeline:
    """The faults of one part: which are active when, and the edges not acted on yet."""

    def __init__(self) -> None:
        self.faults: list[Fault] = []
        self._edges: list[tuple[float, int, Fault, bool]] = []  # (at_s, tie-break, fault, start)
        self._order = itertools.count()

    def add(self, fault: Fault) -> None:
        """Schedule ``fault``; its start and end edges become due at their times."""
        self.faults.append(fault)
        heapq.heappush(self._edges, (fault.start_s, next(self._order), fault, True))
        heapq.heappush(self._edges, (fault.end_s, next(self._order), fault, False))

    def active(self, kind: FaultKind, now_s: float) -> bool:
        """True if a fault of ``kind`` covers ``now_s``."""
        return any(f.kind == kind and f.active(now_s) for f in self.faults)

    @property
    def next_edge_s(self) -> float:
        """Time of the earliest edge not yet popped, s (inf if none)."""
        return self._edges[0][0] if self._edges else math.inf

    def pop_due(self, until_s: float) -> Iterator[tuple[float, Fault, bool]]:
        """(at_s, fault, is_start) of every edge at or before ``until_s``, in time order."""
        while self._edges and self._edges[0][0] <= until_s:
            at_s, _, fault, is_start = heapq.heappop(self._edges)
            yield at_s, fault, is_start


class FaultableChip(SimI2CDevice, Protocol):
    """What a simulated chip offers for fault injection."""

    BOOT_TIME_S: float
    """From power-up to the first ACK, s (a class constant of each chip)."""
    frozen: bool
    """True: the chip ACKs but its data do not change (``stuck``)."""

    def power_on(self) -> None:
        """Put every register and output in its power-on state (the boot time is the caller's)."""


def _nack_error(address: int) -> OSError:
    """What Linux raises for a transaction nobody ACKed."""
    return OSError(errno.EREMOTEIO, f"{_EREMOTEIO_TEXT}: no ACK from 0x{address:02x}")


def _garbage_bytes(rng: np.random.Generator, n: int) -> bytes:
    """``n`` bytes as a broken output stage puts them on SDA (see the module docstring)."""
    draw = rng.random()
    if draw < _STUCK_BUS_P:
        return bytes(n)
    if draw < 2 * _STUCK_BUS_P:
        return b"\xff" * n
    return rng.integers(0, 256, size=n, dtype=np.uint8).tobytes()


class FaultyChip:
    """A chip as the bus sees it under its fault timeline: attach this, not the chip, to the bus."""

    def __init__(
        self, chip: FaultableChip, now_s: Callable[[], float], rng: np.random.Generator
    ) -> None:
        self.chip = chip
        self.address = chip.address
        self.timeline = FaultTimeline()
        self._now_s = now_s
        self._rng = rng
        self._hung: set[Fault] = set()  # hang faults already served

    @property
    def read_byte_service_s(self) -> float:
        """The chip's own pace of reads (SimI2CBus stretches the clock to it), if it has one."""
        return float(getattr(self.chip, "read_byte_service_s", 0.0))

    def inject(self, kind: str, start_s: float, duration_s: float) -> None:
        """Add a fault (module docstring); ValueError for an unknown kind or bad times."""
        self.timeline.add(make_fault(kind, start_s, duration_s))

    def catch_up(self, until_s: float) -> None:
        """Apply the state changes of every fault edge at or before ``until_s``."""
        for at_s, fault, is_start in self.timeline.pop_due(until_s):
            if fault.kind == "stuck":
                self.chip.frozen = self.timeline.active("stuck", at_s)
            elif fault.kind == "gone" or (fault.kind == "reset" and is_start):
                # Power lost (state gone, outputs off) or power back (boot from its state).
                self.chip.power_on()

    # --- SimI2CDevice ---------------------------------------------------------------------------

    def i2c_write(self, data: bytes) -> None:
        """The chip's write unless a fault keeps it from ACKing."""
        self._check_answers()
        self.chip.i2c_write(data)

    def i2c_read(self, n: int) -> bytes:
        """The chip's read, replaced by random bytes under ``garbage``."""
        now = self._check_answers()
        data = self.chip.i2c_read(n)
        if self.timeline.faults and self.timeline.active("garbage", now):
            return _garbage_bytes(self._rng, n)
        return data

    def _check_answers(self) -> float:
        now = self._now_s()
        if not self.timeline.faults:  # every access of a healthy chip: nothing to check
            return now
        if self.timeline.next_edge_s <= now:
            self.catch_up(now)
        if any(self._silent(f, now) for f in self.timeline.faults):
            raise _nack_error(self.address)
        for fault in self.timeline.faults:
            if fault.kind == "hang" and fault.active(now) and fault not in self._hung:
                self._hung.add(fault)
                wall_sleep(fault.duration_s)  # wall time, on purpose (module docstring)
        return now

    def _silent(self, fault: Fault, now_s: float) -> bool:
        boot_s = self.chip.BOOT_TIME_S
        if fault.kind == "nack":
            return fault.active(now_s)
        if fault.kind == "gone":
            return fault.start_s <= now_s < fault.end_s + boot_s
        if fault.kind == "reset":
            return fault.start_s <= now_s < fault.start_s + max(fault.duration_s, boot_s)
        return False
