"""BNO055 IMU adapter over adafruit_bno055.BNO055_I2C: library init and mode, burst data reads.

Datasheet parts used (summarised in docs/hardware.md section 4): CHIP_ID 0x00 (0xA0), OPR_MODE
0x3D (AMG 0x07, NDOF_FMC_OFF 0x0B, NDOF 0x0C), CALIB_STAT 0x35, and the data registers from
0x08 (accel, mag, gyro, then the euler heading at 0x1A; little-endian int16), contiguous, so one
transaction reads them: 18 bytes, and 2 more for the heading in a fusion mode. The euler roll and
pitch (0x1C..0x1F) are never read: tilt comes from the accelerometer (control/attitude.py).
UNIT_SEL 0x3B stays at its power-on default (m/s^2, dps, degrees), which the scales here assume.
The library's own properties cost an OPR_MODE read plus one transaction per vector; on a slow,
clock-stretched Pi bus that matters, hence the burst read through the library's i2c_device.
"""

import math
import struct
from dataclasses import dataclass
from typing import Any

import adafruit_bno055
from adafruit_bus_device.i2c_device import I2CDevice

from zodiaq_fw.errors import ConfigError, DeviceNotFoundError, SensorReadError

_CHIP_ID = 0xA0
_REG_CHIP_ID = 0x00
_REG_PAGE_ID = 0x07
_REG_OPR_MODE = 0x3D
_REG_DATA_START = 0x08  # ACC_DATA_X_LSB; mag 0x0E, gyro 0x14, euler heading 0x1A follow
_DATA_LEN = 18  # 0x08..0x19: accel, mag, gyro
_FUSION_DATA_LEN = 20  # and EUL_HEADING 0x1A..0x1B
# Each block length's little-endian int16 words, made once rather than a format string a read.
_UNPACK_WORDS = {n: struct.Struct(f"<{n // 2}h").unpack for n in (_DATA_LEN, _FUSION_DATA_LEN)}
_ACCEL_LSB_PER_MPS2 = 100.0
_MAG_LSB_PER_UT = 16.0
_GYRO_LSB_PER_DPS = 16.0
_EULER_LSB_PER_DEG = 16.0

# name -> (OPR_MODE value, produces fused euler angles); all three modes run all three sensors.
MODES: dict[str, tuple[int, bool]] = {
    "amg": (adafruit_bno055.AMG_MODE, False),
    "ndof": (adafruit_bno055.NDOF_MODE, True),
    "ndof_fmc_off": (adafruit_bno055.NDOF_FMC_OFF_MODE, True),
}

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class ImuReading:
    """One IMU sample in the sensor frame.

    fusion_heading_deg: the chip's fused heading (deg), only in fusion modes (None otherwise).
    """

    accel_mps2: Vec3
    mag_ut: Vec3
    gyro_radps: Vec3
    fusion_heading_deg: float | None


def decode_data_block(block: bytes) -> ImuReading:
    """Decode the 18 bytes read from 0x08 (or 20 with the fusion heading) into an ImuReading."""
    unpack = _UNPACK_WORDS.get(len(block))
    if unpack is None:
        raise ValueError(
            f"BNO055 data block is {len(block)} bytes, want {_DATA_LEN} or {_FUSION_DATA_LEN}"
        )
    raw = unpack(block)
    return ImuReading(
        accel_mps2=_vec3(raw[0:3], 1.0 / _ACCEL_LSB_PER_MPS2),
        mag_ut=_vec3(raw[3:6], 1.0 / _MAG_LSB_PER_UT),
        gyro_radps=_vec3(raw[6:9], math.radians(1.0 / _GYRO_LSB_PER_DPS)),
        fusion_heading_deg=raw[9] / _EULER_LSB_PER_DEG if len(raw) > 9 else None,
    )


def _vec3(raw: tuple[int, ...], scale: float) -> Vec3:
    return (raw[0] * scale, raw[1] * scale, raw[2] * scale)


class BNO055Imu:
    """A BNO055 on an I2C bus with the busio surface; blocking, run it in the bus worker thread."""

    def __init__(
        self, i2c: Any, address: int = 0x28, mode: str = "amg", bus_name: str = "i2c-1"
    ) -> None:
        """Probe, check the chip id, let the library reset and configure (~0.8 s), set ``mode``."""
        self._name = f"BNO055 @{address:#04x} on {bus_name}"
        if mode not in MODES:
            raise ConfigError(f"{self._name}: mode {mode!r} is not one of {sorted(MODES)}")
        self._opr_mode, self._fusion = MODES[mode]
        self.mode = mode
        self._check_chip_id(i2c, address)
        try:
            self._sensor = adafruit_bno055.BNO055_I2C(i2c, address)
            self._sensor.mode = self._opr_mode
        except ValueError as err:  # I2CDevice's probe: "No I2C device at address"
            raise DeviceNotFoundError(f"{self._name}: no answer") from err
        except RuntimeError as err:  # the library's chip id check
            raise DeviceNotFoundError(f"{self._name}: {err}") from err
        except OSError as err:
            raise DeviceNotFoundError(f"{self._name}: init failed: {err}") from err
        self._out = bytes([_REG_DATA_START])
        self._block = bytearray(_FUSION_DATA_LEN if self._fusion else _DATA_LEN)

    def _check_chip_id(self, i2c: Any, address: int) -> None:
        # Checked here, not left to the library, so the error names the id seen. Page 0 is
        # selected first: a run that died between the library's page switches leaves page 1 on.
        chip_id = bytearray(1)
        try:
            device = I2CDevice(i2c, address)
            with device:
                device.write(bytes([_REG_PAGE_ID, 0x00]))
                device.write_then_readinto(bytes([_REG_CHIP_ID]), chip_id)
        except ValueError as err:
            raise DeviceNotFoundError(f"{self._name}: no answer") from err
        except OSError as err:
            raise DeviceNotFoundError(f"{self._name}: no answer: {err}") from err
        if chip_id[0] != _CHIP_ID:
            raise DeviceNotFoundError(
                f"{self._name}: chip id {chip_id[0]:#04x}, want {_CHIP_ID:#04x} (not a BNO055?)"
            )

    def read(self) -> ImuReading:
        """One burst read of accel, mag, gyro (and the fused heading in fusion modes).

        An all-zero accelerometer means the chip is in CONFIG mode (it reset itself, e.g. after a
        brown-out): gravity is never exactly zero on all three axes, so that is refused.
        """
        try:
            with self._sensor.i2c_device as device:
                device.write_then_readinto(self._out, self._block)
        except OSError as err:
            raise SensorReadError(f"{self._name}: data read failed: {err}") from err
        reading = decode_data_block(bytes(self._block))
        if reading.accel_mps2 == (0.0, 0.0, 0.0):
            raise SensorReadError(f"{self._name}: all-zero data (chip reset or in CONFIG mode?)")
        return reading

    def mode_ok(self) -> bool:
        """True if OPR_MODE still holds the mode set (a brown-out leaves CONFIG mode)."""
        mode = bytearray(1)
        try:
            with self._sensor.i2c_device as device:
                device.write_then_readinto(bytes([_REG_OPR_MODE]), mode)
        except OSError as err:
            raise SensorReadError(f"{self._name}: OPR_MODE read failed: {err}") from err
        return mode[0] & 0x0F == self._opr_mode

    def reconfigure(self) -> None:
        """Set page 0 and the operating mode again (after a brown-out or a mode change).

        Cheaper than the library's init (no chip reset, ~30 ms of mode-switch waits instead of
        ~0.8 s), so the bus worker is not held while the motors wait.
        """
        try:
            with self._sensor.i2c_device as device:
                device.write(bytes([_REG_PAGE_ID, 0x00]))
            self._sensor.mode = self._opr_mode
        except OSError as err:
            raise SensorReadError(f"{self._name}: set-up failed: {err}") from err

    def calibration_status(self) -> tuple[int, int, int, int]:
        """(sys, gyro, accel, mag) calibration levels, each 0 (none) .. 3 (full)."""
        try:
            sys_cal, gyro_cal, accel_cal, mag_cal = self._sensor.calibration_status
        except OSError as err:
            raise SensorReadError(f"{self._name}: CALIB_STAT read failed: {err}") from err
        return int(sys_cal), int(gyro_cal), int(accel_cal), int(mag_cal)
