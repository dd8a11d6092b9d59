"""MS5837-30BA / MS5837-02BA pressure and temperature sensor driver over the smbus2 surface.

Datasheet parts used (summarised in docs/hardware.md section 3): the command set (reset 0x1E,
PROM read 0xA0 + 2i, convert D1/D2 per OSR, ADC read 0x00), the PROM CRC-4, the product version
in PROM word 0, and the first- and second-order compensation of both models.

The driver never sleeps: after ``reset()`` the caller waits ``RESET_TIME_S``, and after
``start_pressure()`` / ``start_temperature()`` it waits ``conversion_time_s`` before ``read_adc()``,
so the daemon can await ``asyncio.sleep`` while the chip converts.
"""

import logging
from collections.abc import Sequence
from typing import Protocol

from zodiaq_fw.errors import ConfigError, DeviceNotFoundError, SensorReadError

log = logging.getLogger(__name__)

OSR_VALUES = (256, 512, 1024, 2048, 4096, 8192)
MODELS = ("30BA", "02BA")

# Datasheet maximum conversion times (s) per OSR; the typical values are ~10 % shorter.
_CONVERSION_TIME_MAX_S = {
    256: 0.60e-3,
    512: 1.17e-3,
    1024: 2.28e-3,
    2048: 4.54e-3,
    4096: 9.04e-3,
    8192: 18.08e-3,
}

_CMD_RESET = 0x1E
_CMD_ADC_READ = 0x00
_CMD_PROM_READ = 0xA0
_CMD_CONVERT_D1 = 0x40  # + 2 * OSR index; D2 = D1 + 0x10
_CMD_D2_OFFSET = 0x10
_PROM_WORDS = 7  # C0..C6; the datasheet's "word 7" is only a zero pad for the CRC

# Product version codes (PROM word 0, bits 11..5) and the model each one identifies.
_VERSION_MODEL = {0x1A: "30BA", 0x00: "02BA", 0x15: "02BA"}


class SMBusLike(Protocol):
    """The part of smbus2.SMBus this driver uses."""

    def write_byte(self, i2c_addr: int, value: int) -> None: ...

    def read_i2c_block_data(self, i2c_addr: int, register: int, length: int) -> list[int]: ...


def conversion_time_s(osr: int) -> float:
    """Datasheet maximum conversion time for one D1 or D2 conversion at ``osr``, in seconds."""
    try:
        return _CONVERSION_TIME_MAX_S[osr]
    except KeyError:
        raise ConfigError(f"MS5837 osr: {osr!r} is not one of {OSR_VALUES}") from None


def crc4(prom_words: Sequence[int]) -> int:
    """CRC-4 of the PROM as the datasheet computes it (word 0's CRC nibble and word 7 taken as 0).

    ``prom_words`` holds C0..C6 (a C7, if given, is ignored). Returns the 4-bit CRC, to compare
    with ``prom_words[0] >> 12``.
    """
    if len(prom_words) < _PROM_WORDS:
        raise ValueError(f"crc4 needs {_PROM_WORDS} PROM words (C0..C6), got {len(prom_words)}")
    words = [prom_words[0] & 0x0FFF, *prom_words[1:_PROM_WORDS], 0]
    rem = 0
    for word in words:
        for byte in (word >> 8, word & 0xFF):
            rem ^= byte
            for _ in range(8):
                rem = ((rem << 1) ^ 0x3000) if rem & 0x8000 else (rem << 1)
                rem &= 0xFFFF
    return (rem >> 12) & 0xF


def compensate(model: str, prom: Sequence[int], d1: int, d2: int) -> tuple[float, float]:
    """Compensated (pressure_pa, temperature_c) from raw D1, D2, first and second order.

    Evaluated in real arithmetic rather than the datasheet's truncating integer steps, so the
    result keeps sub-count resolution (a 30BA count is ~0.7 Pa, its integer output step 10 Pa).
    """
    if model not in MODELS:
        raise ConfigError(f"MS5837 model: {model!r} is not one of {MODELS}")
    if len(prom) < _PROM_WORDS:
        raise ValueError(f"compensate needs {_PROM_WORDS} PROM words (C0..C6), got {len(prom)}")
    c1, c2, c3, c4, c5, c6 = prom[1:_PROM_WORDS]
    d_t = d2 - c5 * 2.0**8
    temp = 2000.0 + d_t * c6 / 2.0**23  # 0.01 C
    t_dev_sq = (temp - 2000.0) ** 2
    if model == "30BA":
        off = c2 * 2.0**16 + c4 * d_t / 2.0**7
        sens = c1 * 2.0**15 + c3 * d_t / 2.0**8
        if temp < 2000.0:
            t_i = 3.0 * d_t**2 / 2.0**33
            off_i = 3.0 * t_dev_sq / 2.0
            sens_i = 5.0 * t_dev_sq / 2.0**3
            if temp < -1500.0:
                off_i += 7.0 * (temp + 1500.0) ** 2
                sens_i += 4.0 * (temp + 1500.0) ** 2
        else:
            t_i = 2.0 * d_t**2 / 2.0**37
            off_i = t_dev_sq / 2.0**4
            sens_i = 0.0
        p_counts = (d1 * (sens - sens_i) / 2.0**21 - (off - off_i)) / 2.0**13
        pressure_pa = p_counts * 10.0  # 0.1 mbar
    else:
        off = c2 * 2.0**17 + c4 * d_t / 2.0**6
        sens = c1 * 2.0**16 + c3 * d_t / 2.0**7
        if temp < 2000.0:
            t_i = 11.0 * d_t**2 / 2.0**35
            off_i = 31.0 * t_dev_sq / 2.0**3
            sens_i = 63.0 * t_dev_sq / 2.0**5
        else:
            t_i = off_i = sens_i = 0.0
        p_counts = (d1 * (sens - sens_i) / 2.0**21 - (off - off_i)) / 2.0**15
        pressure_pa = p_counts  # 0.01 mbar = 1 Pa
    return pressure_pa, (temp - t_i) / 100.0


class MS5837:
    """One MS5837 on one bus; every method is one short bus transaction (or none)."""

    RESET_TIME_S = 0.01

    def __init__(
        self,
        bus: SMBusLike,
        address: int = 0x76,
        model: str = "30BA",
        bus_name: str = "i2c-1",
        osr: int = 4096,
    ) -> None:
        """Configure only; the bus is first touched by ``reset()``."""
        self._name = f"MS5837 @{address:#04x} on {bus_name}"
        if model not in MODELS:
            raise ConfigError(f"{self._name}: model {model!r} is not one of {MODELS}")
        if osr not in OSR_VALUES:
            raise ConfigError(f"{self._name}: osr {osr!r} is not one of {OSR_VALUES}")
        self._bus = bus
        self.address = address
        self.model = model
        self.bus_name = bus_name
        self.osr = osr
        self._prom: tuple[int, ...] | None = None

    @property
    def conversion_time_s(self) -> float:
        """Maximum conversion time at ``self.osr``, in seconds."""
        return conversion_time_s(self.osr)

    @property
    def prom(self) -> tuple[int, ...] | None:
        """C0..C6 as loaded by ``load_prom()``, or None before."""
        return self._prom

    def reset(self) -> None:
        """Send the reset command; the caller waits ``RESET_TIME_S`` before ``load_prom()``.

        Raises DeviceNotFoundError if the chip does not acknowledge (this is the first contact).
        """
        try:
            self._bus.write_byte(self.address, _CMD_RESET)
        except OSError as err:
            raise DeviceNotFoundError(f"{self._name}: no answer to reset: {err}") from err

    def load_prom(self) -> None:
        """Read C0..C6, check the CRC-4 and the product version against the configured model.

        A version that names the other model is refused (its formulas would give a pressure off
        by a factor of ~2..8, i.e. a confidently wrong depth); an unknown version is only logged,
        because undocumented revisions of a part exist and the CRC already vouches for the data.
        """
        words: list[int] = []
        try:
            for i in range(_PROM_WORDS):
                msb, lsb = self._bus.read_i2c_block_data(self.address, _CMD_PROM_READ + 2 * i, 2)
                words.append((msb << 8) | lsb)
        except OSError as err:
            raise SensorReadError(f"{self._name}: PROM read failed: {err}") from err
        except ValueError as err:
            raise SensorReadError(f"{self._name}: PROM read returned a short block") from err
        stored_crc = words[0] >> 12
        computed_crc = crc4(words)
        if stored_crc != computed_crc:
            raise SensorReadError(
                f"{self._name}: PROM CRC mismatch {computed_crc:#x} != {stored_crc:#x}"
            )
        version = (words[0] >> 5) & 0x7F
        version_model = _VERSION_MODEL.get(version)
        if version_model is None:
            log.warning(
                "%s: unknown product version %#04x; using the configured %s formulas",
                self._name,
                version,
                self.model,
            )
        elif version_model != self.model:
            raise SensorReadError(
                f"{self._name}: PROM product version {version:#04x} is a {version_model}, "
                f"configured model is {self.model}"
            )
        self._prom = tuple(words)

    def start_pressure(self) -> None:
        """Start a D1 (pressure) conversion at ``self.osr``."""
        self._command(_CMD_CONVERT_D1 + 2 * OSR_VALUES.index(self.osr), "start D1 conversion")

    def start_temperature(self) -> None:
        """Start a D2 (temperature) conversion at ``self.osr``."""
        cmd = _CMD_CONVERT_D1 + _CMD_D2_OFFSET + 2 * OSR_VALUES.index(self.osr)
        self._command(cmd, "start D2 conversion")

    def read_adc(self) -> int:
        """Read the 24-bit result of the last conversion.

        The chip answers 0 when the conversion has not finished or the result was already read.
        """
        try:
            data = self._bus.read_i2c_block_data(self.address, _CMD_ADC_READ, 3)
        except OSError as err:
            raise SensorReadError(f"{self._name}: ADC read failed: {err}") from err
        if len(data) != 3:
            raise SensorReadError(f"{self._name}: ADC read returned {len(data)} bytes, want 3")
        value = (data[0] << 16) | (data[1] << 8) | data[2]
        if value == 0:
            raise SensorReadError(
                f"{self._name}: ADC read 0 (conversion not finished, or result already read)"
            )
        return value

    def compute(self, d1: int, d2: int) -> tuple[float, float]:
        """(pressure_pa, temperature_c) from raw D1 and D2 with this chip's PROM."""
        if self._prom is None:
            raise SensorReadError(f"{self._name}: PROM not loaded (reset() and load_prom() first)")
        return compensate(self.model, self._prom, d1, d2)

    def _command(self, cmd: int, what: str) -> None:
        try:
            self._bus.write_byte(self.address, cmd)
        except OSError as err:
            raise SensorReadError(
                f"{self._name}: {what} (command {cmd:#04x}) failed: {err}"
            ) from err
