"""SHT31 (SHT3x-DIS) temperature / humidity adapter over adafruit_sht31d.SHT31D (leak watch).

Datasheet parts used (summarised in docs/hardware.md section 6): single shot, high
repeatability, no clock stretching (command 0x2400, >= 15.5 ms conversion, 6-byte answer with a
CRC-8 per word), soft reset 0x30A2. The library does the protocol and the CRC; this adapter pins
the mode and translates its errors.

Cost: one single-shot measurement per ``read()`` (2-byte command, 15.5 ms of library sleep in the
bus worker thread, 6-byte read), and temperature and humidity come from that same measurement.
The library's public properties each run a measurement of their own (two per pair, and T and RH
from different samples, which also hides a stuck chip: its repeated words look new); its
``_read()`` returns both values of one single-shot measurement, so that is what is called.
"""

from typing import Any

import adafruit_sht31d

from zodiaq_fw.errors import ConfigError, DeviceNotFoundError, SensorReadError

ADDRESSES = (0x44, 0x45)


class SHT31Env:
    """An SHT31 on an I2C bus with the busio surface; blocking, run it in the bus worker thread."""

    def __init__(self, i2c: Any, address: int = 0x44, bus_name: str = "i2c-1") -> None:
        """Probe and soft-reset the sensor; absent -> DeviceNotFoundError."""
        self._name = f"SHT31 @{address:#04x} on {bus_name}"
        if address not in ADDRESSES:
            raise ConfigError(f"{self._name}: address must be one of 0x44, 0x45")
        try:
            sensor = adafruit_sht31d.SHT31D(i2c, address)
        except ValueError as err:  # I2CDevice's probe: "No I2C device at address"
            raise DeviceNotFoundError(f"{self._name}: no answer") from err
        except OSError as err:
            raise DeviceNotFoundError(f"{self._name}: no answer to soft reset: {err}") from err
        # These are the library defaults; pinned so a library change cannot switch to clock
        # stretching, which the Pi's I2C controller handles badly.
        sensor.mode = adafruit_sht31d.MODE_SINGLE
        sensor.repeatability = adafruit_sht31d.REP_HIGH
        sensor.clock_stretching = False
        self._sensor = sensor

    def read(self) -> tuple[float, float]:
        """(temp_c, rh_pct) of one single-shot measurement (see the module docstring)."""
        try:
            temp_c, rh_pct = self._sensor._read()  # noqa: SLF001 - the module docstring says why
            temp_c, rh_pct = float(temp_c), float(rh_pct)
        except RuntimeError as err:  # the library's "CRC mismatch"
            raise SensorReadError(f"{self._name}: {err}") from err
        except OSError as err:
            raise SensorReadError(f"{self._name}: measurement failed: {err}") from err
        return temp_c, rh_pct
