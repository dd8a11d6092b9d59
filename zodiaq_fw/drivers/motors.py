"""The 12 DC motors: three Adafruit DC Motor HATs (PCA9685 + 2 x TB6612) via adafruit_motorkit.

Datasheet / library parts used (summarised in design/hardware.md sections 1 and 5): HAT addresses
0x60..0x62, MotorKit channels 1..4 per HAT, ``DCMotor.throttle`` semantics (0 = brake, sign =
direction, duty = int(0xFFFF |t|) at 12-bit resolution). This module is the last line of the
throttle cap: whatever asks, no motor is commanded beyond it.
"""

import errno
import logging
import math
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from adafruit_bus_device.i2c_device import I2CDevice
from adafruit_motorkit import MotorKit

from zodiaq_fw.errors import ActuatorWriteError, ConfigError, DeviceNotFoundError

log = logging.getLogger(__name__)

HAT_ADDRESSES = (0x60, 0x61, 0x62)
CHANNELS_PER_HAT = 4
# PCA9685 registers read back for the health check (datasheet 7.3): MODE1 and PRE_SCALE.
_MODE1 = 0x00
_PRE_SCALE = 0xFE
_MODE1_RESTART = 0x80  # a status bit: reads 1 while a restart is pending, not part of the set-up


@dataclass(frozen=True)
class MotorWiring:
    """Where motor ``motor`` (1..12) is wired: HAT address, MotorKit channel 1..4, polarity +-1."""

    motor: int
    hat_address: int
    channel: int
    polarity: int


def default_wiring(polarities: Sequence[int] = (1,) * 12) -> tuple[MotorWiring, ...]:
    """The default map: motor i on HAT (i-1)//4 (0x60, 0x61, 0x62), channel ((i-1) % 4) + 1."""
    return tuple(
        MotorWiring(
            motor=i + 1,
            hat_address=HAT_ADDRESSES[i // CHANNELS_PER_HAT],
            channel=i % CHANNELS_PER_HAT + 1,
            polarity=polarity,
        )
        for i, polarity in enumerate(polarities)
    )


def _check_wiring(wiring: Sequence[MotorWiring], cap: float) -> None:
    if not (0.0 <= cap <= 1.0):
        raise ConfigError(f"motors cap: {cap!r} must be within 0..1")
    motors = sorted(w.motor for w in wiring)
    if motors != list(range(1, len(wiring) + 1)):
        raise ConfigError(
            f"motors wiring: motor numbers {motors} must be 1..{len(wiring)}, once each"
        )
    seen: dict[tuple[int, int], int] = {}
    for w in wiring:
        if not 1 <= w.channel <= CHANNELS_PER_HAT:
            raise ConfigError(f"motors wiring: motor {w.motor} channel {w.channel!r} not in 1..4")
        if w.polarity not in (1, -1):
            raise ConfigError(f"motors wiring: motor {w.motor} polarity {w.polarity!r} not +1/-1")
        key = (w.hat_address, w.channel)
        if key in seen:
            raise ConfigError(
                f"motors wiring: motors {seen[key]} and {w.motor} share HAT "
                f"{w.hat_address:#04x} channel {w.channel}"
            )
        seen[key] = w.motor


class MotorBank:
    """All motors; blocking, run it in the bus worker thread.

    A lock serialises every write, so the loop-stall watchdog thread may stop the motors while
    the bus worker is idle (on the Pi each I2C transfer is atomic in the kernel anyway).
    """

    def __init__(
        self, i2c: Any, wiring: Sequence[MotorWiring], cap: float, bus_name: str = "i2c-1"
    ) -> None:
        """Build one MotorKit per HAT that answers and command every motor on them to 0.

        A HAT that does not answer is listed in ``missing`` (its motors stay unknown) instead of
        stopping the others from being stopped: a run that was killed may have left them turning.
        """
        _check_wiring(wiring, cap)
        self.cap = float(cap)
        self.bus_name = bus_name
        self._i2c = i2c
        self._lock = threading.Lock()
        self._wiring = tuple(sorted(wiring, key=lambda w: w.motor))
        self._dc_motors: list[Any] = [None] * len(self._wiring)
        # NaN = unknown: forces a write. stop_all() makes the cache match the chips from the start.
        self._last: list[float] = [math.nan] * len(self._wiring)
        self.missing: dict[int, str] = {}  # HAT address -> why it could not be set up
        self._expected: dict[int, tuple[int, int]] = {}  # HAT -> (MODE1, PRE_SCALE) after set-up
        for address in self.hat_addresses:
            try:
                self.setup_hat(address)
            except DeviceNotFoundError as err:
                self.missing[address] = str(err)
        self.stop_all(only_present=True)

    @property
    def hat_addresses(self) -> tuple[int, ...]:
        return tuple(sorted({w.hat_address for w in self._wiring}))

    def motors_on(self, address: int) -> tuple[int, ...]:
        """Motor numbers wired to the HAT at address."""
        return tuple(w.motor for w in self._wiring if w.hat_address == address)

    def setup_hat(self, address: int) -> None:
        """(Re-)initialise one HAT (MODE1, prescaler, PWM pins) and forget what its outputs hold.

        After a brown-out the chip is asleep with every output off; a fresh MotorKit writes the
        whole set-up again, and the next set_throttles() rewrites each of its motors.
        """
        hat = f"motor HAT (PCA9685) @{address:#04x} on {self.bus_name}"
        with self._lock:
            try:
                kit = MotorKit(i2c=self._i2c, address=address)
                for i, w in enumerate(self._wiring):
                    if w.hat_address == address:
                        self._last[i] = math.nan
                        # First access to motorN drives its PWM pin full on (one bus write).
                        self._dc_motors[i] = getattr(kit, f"motor{w.channel}")
                self._expected[address] = self._read_config(address)
            except ValueError as err:  # I2CDevice's probe: "No I2C device at address"
                raise DeviceNotFoundError(f"{hat}: no answer") from err
            except OSError as err:
                raise DeviceNotFoundError(f"{hat}: init failed: {err}") from err
        self.missing.pop(address, None)

    def hat_ok(self, address: int) -> bool:
        """Read back MODE1 and PRE_SCALE: True if the HAT still holds its set-up.

        Raises ActuatorWriteError if it does not answer.
        """
        with self._lock:
            try:
                return self._read_config(address) == self._expected.get(address)
            except OSError as err:
                raise ActuatorWriteError(
                    f"motor HAT (PCA9685) @{address:#04x} on {self.bus_name}: no answer: {err}"
                ) from err

    def _read_config(self, address: int) -> tuple[int, int]:
        device = I2CDevice(self._i2c, address, probe=False)
        mode1, prescale = bytearray(1), bytearray(1)
        with device:
            device.write_then_readinto(bytes([_MODE1]), mode1)
            device.write_then_readinto(bytes([_PRE_SCALE]), prescale)
        return mode1[0] & ~_MODE1_RESTART & 0xFF, prescale[0]

    @property
    def last_throttles(self) -> tuple[float, ...]:
        """Throttles last written (before polarity), motor 1 first; NaN where a write failed."""
        return tuple(self._last)

    def set_throttles(self, throttles: Sequence[float]) -> tuple[float, ...]:
        """Command ``throttles`` (index 0 = motor 1); return what was commanded (before polarity).

        |t| is clipped to the cap and NaN/inf become 0. Only motors whose commanded value changed
        are written, to save bus time. Every changed motor is tried even if one fails; then
        ActuatorWriteError lists the failures, whose cache entries are left unknown so the next
        call retries them.
        """
        if len(throttles) != len(self._wiring):
            raise ValueError(
                f"set_throttles: got {len(throttles)} values, want {len(self._wiring)}"
            )
        commanded = tuple(self._limit(i, t) for i, t in enumerate(throttles))
        changed = [i for i, t in enumerate(commanded) if t != self._last[i]]
        self._write(changed, commanded, "set_throttles")
        return commanded

    def stop_all(self, only_present: bool = False) -> None:
        """Throttle 0 (brake) to every motor, whatever the cache says; raises after trying all.

        only_present: leave out the HATs listed in ``missing`` (they cannot be written).
        """
        indices = [
            i
            for i, w in enumerate(self._wiring)
            if not (only_present and w.hat_address in self.missing)
        ]
        self._write(indices, (0.0,) * len(self._wiring), "stop_all")

    def _limit(self, index: int, throttle: float) -> float:
        value = float(throttle)
        if not math.isfinite(value):
            log.warning("motor %d: non-finite throttle %r commanded as 0", index + 1, throttle)
            return 0.0
        return max(-self.cap, min(self.cap, value))

    def _write(self, indices: Sequence[int], throttles: Sequence[float], what: str) -> None:
        failures: list[tuple[MotorWiring, OSError]] = []
        with self._lock:
            for i in indices:
                w = self._wiring[i]
                try:
                    if self._dc_motors[i] is None:
                        raise OSError(errno.ENODEV, "HAT not set up")
                    self._dc_motors[i].throttle = throttles[i] * w.polarity
                except OSError as err:
                    self._last[i] = math.nan
                    failures.append((w, err))
                else:
                    self._last[i] = throttles[i]
        if failures:
            listed = "; ".join(f"{self._where(w)}: {err}" for w, err in failures)
            raise ActuatorWriteError(f"{what}: {len(failures)} motor(s) failed: {listed}") from (
                failures[0][1]
            )

    def _where(self, w: MotorWiring) -> str:
        return f"motor {w.motor} (HAT @{w.hat_address:#04x} channel {w.channel}) on {self.bus_name}"
