"""The 12 DC motors: three Adafruit DC Motor HATs (PCA9685 + 2 x TB6612) via adafruit_motorkit.

Datasheet / library parts used (summarised in docs/hardware.md sections 1 and 5): HAT addresses
0x60..0x62, MotorKit channels 1..4 per HAT, ``DCMotor.throttle`` semantics (0 = brake, sign =
direction, duty = int(0xFFFF |t|) at 12-bit resolution). This module is the last line of the
throttle cap: whatever asks, no motor is commanded beyond it.

Two writers (config motors.writer). ``motorkit``: DCMotor.throttle, which rewrites both inputs
of a changed motor (two 5-byte transactions), idle input and unchanged ON registers included.
``direct`` (the default): the same register values, computed here as adafruit_motor and
adafruit_pca9685 compute them, but only the bytes that changed go out, in one transaction per
motor (a small throttle change is one or two OFF bytes). MotorKit still does the set-up.
"""

import dataclasses
import errno
import logging
import math
import struct
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from adafruit_bus_device.i2c_device import I2CDevice
from adafruit_motorkit import MotorKit

from zodiaq_fw.errors import ActuatorWriteError, ConfigError, DeviceNotFoundError

log = logging.getLogger(__name__)

HAT_ADDRESSES = (0x60, 0x61, 0x62)
CHANNELS_PER_HAT = 4
# PCA9685 registers (datasheet 7.3; docs/hardware.md section 5).
_MODE1 = 0x00
_LED0 = 0x06  # LEDn_ON_L..LEDn_OFF_H at 0x06 + 4n
_PRE_SCALE = 0xFE
_MODE1_RESTART = 0x80  # a status bit: reads 1 while a restart is pending, not part of the set-up
_MODE1_AI = 0x20  # register auto-increment
_MODE1_SLEEP = 0x10
_FULL = 0x10  # bit 4 of LEDn_ON_H (full on) / LEDn_OFF_H (full off)
# 25 MHz / 4096 / 1600 Hz - 1, rounded: MotorKit's 1600 Hz (1526 Hz real).
_PRESCALE_1600_HZ = 3
# MotorKit motorN -> (PWM, IN+, IN-) channels of the PCA9685 (adafruit_motorkit).
_MOTOR_CHANNELS = {1: (8, 9, 10), 2: (13, 11, 12), 3: (2, 3, 4), 4: (7, 5, 6)}
# A motor's drive read back from the chip matches what was commanded within this: int(0xFFFF |t|)
# and the 12-bit PWM leave at most 0.00026 (1.06 steps of 1/4096, over every throttle), so 2 steps
# keep a margin. At 0.002 (8 steps) a stuck chip passed while its commands wiggled around what it
# held (the heading hold's 0.003 in a descent or BLIND): seen 0.3-14.9 s after the freeze.
_READBACK_TOLERANCE = 2.0 / 4096.0
WRITERS = ("direct", "motorkit")
# Unchanged bytes between two changed ones are rewritten rather than a second transaction begun:
# a transaction costs START, address, register and STOP (about 2.5 bytes of wire time).
MERGE_GAP_BYTES = 2


def _channel_words(duty: int) -> tuple[int, int]:
    """(LEDn_ON, LEDn_OFF) for a 16-bit duty cycle, as adafruit_pca9685's duty_cycle writes them."""
    if duty == 0xFFFF:
        return 0x1000, 0  # full on
    if duty < 0x10:
        return 0, 0x1000  # full off
    return 0, duty >> 4


_PACK_INPUTS = struct.Struct("<HHHH").pack  # IN+ (ON, OFF) then IN- (ON, OFF), little-endian
_BRAKE = _PACK_INPUTS(0x1000, 0, 0x1000, 0)  # both inputs full on
_IDLE = _channel_words(0)


def input_registers(throttle: float) -> bytes:
    """The 8 register bytes of a motor's IN+ then IN- channel (adjacent on every HAT motor) for
    a throttle in -1..1, as adafruit_motor's DCMotor (fast decay) sets them: 0 brakes."""
    if throttle == 0.0:
        return _BRAKE
    on, off = _channel_words(int(0xFFFF * abs(throttle)))
    if throttle > 0.0:
        return _PACK_INPUTS(on, off, *_IDLE)
    return _PACK_INPUTS(*_IDLE, on, off)


def changed_runs(old: bytes | None, new: bytes) -> list[tuple[int, int]]:
    """[start, end) ranges of new that differ from old (all of new when old is unknown), runs
    at most MERGE_GAP_BYTES apart joined."""
    if old is None:
        return [(0, len(new))]
    if old == new:  # the usual case for a motor whose throttle moved by less than one PWM step
        return []
    # Every tick for every changed motor: the first and last differing byte from the bits of
    # old XOR new; when they are close enough, one run (the usual case: one OFF word changed).
    bits = int.from_bytes(old, "little") ^ int.from_bytes(new, "little")
    first = ((bits & -bits).bit_length() - 1) >> 3
    last = (bits.bit_length() - 1) >> 3
    if last - first - 1 <= MERGE_GAP_BYTES:
        return [(first, last + 1)]
    differ = [i for i, (a, b) in enumerate(zip(old, new)) if a != b]
    start = end = differ[0]
    runs: list[tuple[int, int]] = []
    for i in differ:
        if i - end - 1 > MERGE_GAP_BYTES:
            runs.append((start, end + 1))
            start = i
        end = i
    runs.append((start, end + 1))
    return runs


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
        self,
        i2c: Any,
        wiring: Sequence[MotorWiring],
        cap: float,
        bus_name: str = "i2c-1",
        writer: str = "direct",
    ) -> None:
        """Build one MotorKit per HAT that answers and command every motor on them to 0.

        A HAT that does not answer is listed in ``missing`` (its motors stay unknown) instead of
        stopping the others from being stopped: a run that was killed may have left them turning.
        """
        _check_wiring(wiring, cap)
        if writer not in WRITERS:
            raise ConfigError(f"motors writer: {writer!r} is not one of {', '.join(WRITERS)}")
        self.writer = writer
        self.cap = float(cap)
        self.bus_name = bus_name
        self._i2c = i2c
        self._lock = threading.Lock()
        self._wiring = tuple(sorted(wiring, key=lambda w: w.motor))
        self._dc_motors: list[Any] = [None] * len(self._wiring)
        # The direct writer's (HAT address, first register of the IN+ channel) of each motor.
        self._targets = tuple(
            (w.hat_address, _LED0 + 4 * _MOTOR_CHANNELS[w.channel][1]) for w in self._wiring
        )
        # The direct writer's copy of each motor's 8 input registers on the chip (None: unknown).
        self._registers: list[bytes | None] = [None] * len(self._wiring)
        # NaN = unknown: forces a write. stop_all() makes the cache match the chips from the start.
        self._last: list[float] = [math.nan] * len(self._wiring)
        # What was last asked of each motor (before polarity), whether or not it reached the chip.
        self._commanded: list[float | None] = [None] * len(self._wiring)
        # What each motor's inputs were last read back holding (its throttle; NaN: unknown, never
        # read or the HAT failed a transfer since): the quick check reads the motor told most
        # since then. Kept through a set-up: a chip that takes no writes still holds those.
        self._confirmed: list[float] = [math.nan] * len(self._wiring)
        # HATs that failed a check (read back wrong, or no answer), each with whether a set-up
        # since saw its writes take (setup_hat(verify=True)). A chip that ACKs but takes no
        # writes (stuck) reads back what it held, which is what it is told while the commands
        # do not move (a braked motor, BLIND's constant throttles): a read-back alone does not
        # clear it. Its motors are reported undriven until a full read-back after such a set-up
        # passes.
        self._doubted: dict[int, bool] = {}
        self.missing: dict[int, str] = {}  # HAT address -> why it could not be set up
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

    def setup_hat(self, address: int, verify: bool = False) -> bool:
        """(Re-)initialise one HAT (MODE1, prescaler, PWM pins) and rewrite its motors' outputs;
        False if verify and the chip did not take the set-up's writes (stuck).

        After a brown-out the chip is asleep with every output off. MotorKit's own set-up reads
        MODE1 and writes it back modified, which turns random read-back bytes into SLEEP or
        EXTCLK (EXTCLK sticks until a power cycle), so MODE1 and PRE_SCALE are then written as
        constants: asleep, prescaler, awake with auto-increment.

        verify (a set-up after a failed check, not the one at start-up: a healthy run's traffic
        stays as it was) reads MODE1 back while asleep: 4 bytes more on the wire, once per set-up.
        A stuck chip holds whatever it froze with; written asleep it must read asleep here, and
        written awake it must read awake at the full read-back after (hat_ok): no frozen value
        passes both. It is the cheapest proof that writes take, with nothing to restore: the
        outputs' own registers cannot prove it, as a freeze may hold just what they are told.
        """
        hat = f"motor HAT (PCA9685) @{address:#04x} on {self.bus_name}"
        asleep = bytearray(1)
        with self._lock:
            try:
                kit = MotorKit(i2c=self._i2c, address=address)
                device = I2CDevice(self._i2c, address, probe=False)
                with device:
                    device.write(bytes([_MODE1, _MODE1_AI | _MODE1_SLEEP]))
                    device.write(bytes([_PRE_SCALE, _PRESCALE_1600_HZ]))
                    if verify:
                        device.write_then_readinto(bytes([_MODE1]), asleep)
                    device.write(bytes([_MODE1, _MODE1_AI]))
                for i, w in enumerate(self._wiring):
                    if w.hat_address == address:
                        self._last[i] = math.nan
                        self._registers[i] = None
                        # First access to motorN drives its PWM pin full on (one bus write).
                        self._dc_motors[i] = getattr(kit, f"motor{w.channel}")
            except ValueError as err:  # I2CDevice's probe: "No I2C device at address"
                raise DeviceNotFoundError(f"{hat}: no answer") from err
            except OSError as err:
                raise DeviceNotFoundError(f"{hat}: init failed: {err}") from err
            took = not verify or (asleep[0] & ~_MODE1_RESTART) == (_MODE1_AI | _MODE1_SLEEP)
            if verify:
                self._doubted[address] = took
        self.missing.pop(address, None)
        on_hat = [i for i, w in enumerate(self._wiring) if w.hat_address == address]
        again = [i for i in on_hat if self._commanded[i] is not None]
        if again:
            self._write(again, [t or 0.0 for t in self._commanded], "setup_hat")
        return took

    def hat_ok(self, address: int, full: bool = True) -> bool:
        """Read the HAT back: True if it holds its set-up and every motor's commanded drive, and,
        if it failed a check before, a set-up since saw its writes take (setup_hat(verify=True)).

        A mismatch is read twice; two reads that disagree are not a lost set-up but a bus that
        lies, and raise ActuatorWriteError, as does a HAT that does not answer. full=False reads
        MODE1 and the inputs of one motor (11 bytes on the wire, not 68): a chip that reset wakes
        asleep, without auto-increment; one that stopped taking writes (stuck) no longer holds
        what its motors were told since, so the motor read is the one whose command moved
        farthest from what its inputs were last read holding (the largest error the chip can
        have now). Only a mismatch there goes on to the full read.
        """
        hat = f"motor HAT (PCA9685) @{address:#04x} on {self.bus_name}"
        with self._lock:
            doubted = address in self._doubted
            try:
                if not full and not doubted and self._quick_ok(address):
                    return True
                first = self._read_back(address)
                if self._holds(address, first):
                    if self._doubted.get(address) is False:
                        # It reads right, but a chip that takes no writes may too: not before
                        # a set-up has seen its writes take.
                        return False
                    self._doubted.pop(address, None)
                    for i, w in enumerate(self._wiring):
                        if w.hat_address == address:
                            self._confirmed[i] = self._last[i]
                    return True
                second = self._read_back(address)
            except OSError as err:
                self._forget_hat(address)
                self._doubted[address] = False
                raise ActuatorWriteError(f"{hat}: no answer: {err}") from err
            self._doubted[address] = False
        if second != first:
            raise ActuatorWriteError(f"{hat}: read-back differs between two reads (bus noise?)")
        return False

    def _quick_ok(self, address: int) -> bool:
        """MODE1 as set up, and the inputs of the HAT's motor told most since last read back as
        it was told (its PWM pin is taken as full on: the full read checks it)."""
        if self._read_mode1(address) != _MODE1_AI:
            return False
        moved = [
            (abs(self._last[i] - c) if c == c else math.inf, i)  # c != c: never read back
            for i, (w, c) in enumerate(zip(self._wiring, self._confirmed))
            if w.hat_address == address and math.isfinite(self._last[i])
        ]
        if not moved:
            return True
        _, i = max(moved)
        inputs = bytearray(8)  # IN+ then IN- (adjacent channels, _targets)
        with I2CDevice(self._i2c, address, probe=False) as device:
            device.write_then_readinto(bytes([self._targets[i][1]]), inputs)
        drive = _duty(inputs, 0) - _duty(inputs, 1)
        if abs(drive - self._last[i] * self._wiring[i].polarity) > _READBACK_TOLERANCE:
            return False
        self._confirmed[i] = self._last[i]
        return True

    def _read_mode1(self, address: int) -> int:
        mode1 = bytearray(1)
        with I2CDevice(self._i2c, address, probe=False) as device:
            device.write_then_readinto(bytes([_MODE1]), mode1)
        return mode1[0] & ~_MODE1_RESTART & 0xFF

    def _read_back(self, address: int) -> tuple[int, int, bytes]:
        """(MODE1 without RESTART, PRE_SCALE, the 64 LED registers) of one HAT."""
        device = I2CDevice(self._i2c, address, probe=False)
        mode1, prescale, leds = bytearray(1), bytearray(1), bytearray(64)
        with device:
            device.write_then_readinto(bytes([_MODE1]), mode1)
            device.write_then_readinto(bytes([_PRE_SCALE]), prescale)
            device.write_then_readinto(bytes([_LED0]), leds)
        return mode1[0] & ~_MODE1_RESTART & 0xFF, prescale[0], bytes(leds)

    def _holds(self, address: int, state: tuple[int, int, bytes]) -> bool:
        mode1, prescale, leds = state
        if (mode1, prescale) != (_MODE1_AI, _PRESCALE_1600_HZ):
            return False
        for i, w in enumerate(self._wiring):
            if w.hat_address != address or not math.isfinite(self._last[i]):
                continue
            pwm, in_pos, in_neg = _MOTOR_CHANNELS[w.channel]
            drive = _duty(leds, pwm) * (_duty(leds, in_pos) - _duty(leds, in_neg))
            if abs(drive - self._last[i] * w.polarity) > _READBACK_TOLERANCE:
                return False
        return True

    @property
    def last_throttles(self) -> tuple[float, ...]:
        """Throttles last written (before polarity), motor 1 first; NaN where a write failed or
        the motor's HAT failed a check and has not passed one since (its writes may not take)."""
        if not self._doubted:
            return tuple(self._last)
        doubted = self._doubted
        return tuple(
            [math.nan if w.hat_address in doubted else t for w, t in zip(self._wiring, self._last)]
        )

    def set_polarities(self, polarities: Sequence[int]) -> None:
        """Each motor's wiring polarity (+-1, motor 1 first), e.g. corrected by the self-test;
        a changed motor is written again at the next set_throttles."""
        if len(polarities) != len(self._wiring) or any(p not in (1, -1) for p in polarities):
            raise ValueError(f"set_polarities: {list(polarities)!r}: want 12 of +1/-1")
        with self._lock:
            for i, (w, polarity) in enumerate(zip(self._wiring, polarities)):
                if w.polarity != polarity:
                    self._last[i] = self._confirmed[i] = math.nan
            self._wiring = tuple(
                dataclasses.replace(w, polarity=int(p)) for w, p in zip(self._wiring, polarities)
            )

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
        cap = self.cap
        # Every tick: the in-range comparison first, _limit (and its log line) only when needed.
        commanded = tuple(
            [
                t if -cap <= t <= cap else self._limit(i, t)
                for i, t in enumerate(map(float, throttles))
            ]
        )
        self._commanded = list(commanded)
        last = self._last
        changed = [i for i, t in enumerate(commanded) if t != last[i]]
        if changed:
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
        zeros = [0.0] * len(self._wiring)
        self._commanded = list(zeros)
        for i in indices:
            self._registers[i] = None  # the chip may not hold what the copy says: all of it
        self._write(indices, zeros, "stop_all")

    def _limit(self, index: int, throttle: float) -> float:
        value = float(throttle)
        if not math.isfinite(value):
            log.warning("motor %d: non-finite throttle %r commanded as 0", index + 1, throttle)
            return 0.0
        return max(-self.cap, min(self.cap, value))

    def _write(self, indices: Sequence[int], throttles: Sequence[float], what: str) -> None:
        failures: list[tuple[MotorWiring, OSError]] = []
        direct = self.writer == "direct"
        with self._lock:
            if direct:  # one hold of the bus for the batch, as I2CDevice takes it per transfer
                while not self._i2c.try_lock():
                    time.sleep(0)
            try:
                for i in indices:
                    w = self._wiring[i]
                    try:
                        if self._dc_motors[i] is None:
                            raise OSError(errno.ENODEV, "HAT not set up")
                        if direct:
                            self._write_registers(i, throttles[i] * w.polarity)
                        else:
                            self._dc_motors[i].throttle = throttles[i] * w.polarity
                    except OSError as err:
                        self._last[i] = math.nan
                        failures.append((w, err))
                    else:
                        self._last[i] = throttles[i]
            finally:
                if direct:
                    self._i2c.unlock()
        if failures:
            for address in {w.hat_address for w, _ in failures}:
                self._forget_hat(address)
            listed = "; ".join(f"{self._where(w)}: {err}" for w, err in failures)
            raise ActuatorWriteError(f"{what}: {len(failures)} motor(s) failed: {listed}") from (
                failures[0][1]
            )

    def _write_registers(self, index: int, drive: float) -> None:
        """The direct writer (bus held): only the input register bytes that differ from the chip."""
        new = input_registers(drive)
        old = self._registers[index]
        if old == new:  # a throttle that moved by less than one PWM step: nothing to write
            return
        self._registers[index] = None  # unknown until written
        address, base = self._targets[index]
        for start, end in changed_runs(old, new):
            self._i2c.writeto(address, bytes([base + start]) + new[start:end])
        self._registers[index] = new

    def _forget_hat(self, address: int) -> None:
        """A HAT that failed a transfer may hold anything (or be gone): every motor on it is
        unknown, so each is written, and reported undriven until a write succeeds, even one
        whose command does not change."""
        for i, w in enumerate(self._wiring):
            if w.hat_address == address:
                self._last[i] = self._confirmed[i] = math.nan
                self._registers[i] = None

    def _where(self, w: MotorWiring) -> str:
        return f"motor {w.motor} (HAT @{w.hat_address:#04x} channel {w.channel}) on {self.bus_name}"


def _duty(leds: bytes, channel: int) -> float:
    """Fraction of the PWM period channel 0..15 is high, from its four LED registers."""
    on_l, on_h, off_l, off_h = leds[4 * channel : 4 * channel + 4]
    if off_h & _FULL:
        return 0.0
    if on_h & _FULL:
        return 1.0
    return ((((off_h & 0x0F) << 8) | off_l) - (((on_h & 0x0F) << 8) | on_l)) % 4096 / 4096.0
