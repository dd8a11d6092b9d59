"""SimSHT31: the Sensirion SHT3x-DIS humidity and temperature sensor as its I2C commands answer.

Datasheet parts modelled (summarised in docs/hardware.md section 6): 16-bit commands, MSB first;
single-shot measurement without clock stretching 0x2400/0x240B/0x2416 (high/medium/low
repeatability, 15/6/4 ms: a read header before the result is ready is NACKed) and with clock
stretching 0x2C06/0x2C0D/0x2C10 (the simulated read stretches no clock: data are ready at once);
soft reset 0x30A2 (1.5 ms, NACK while busy), break 0x3093, heater 0x306D/0x3066, status 0xF32D
(2 bytes + CRC), clear status 0x3041, serial number 0x3780 (the command adafruit_sht31d uses);
data T_msb T_lsb CRC RH_msb RH_lsb CRC, CRC-8 poly 0x31, init 0xFF; T = -45 + 175 S_T / 65535,
RH = 100 S_RH / 65535. A result can be read once; a read with no result pending is NACKed.

Not modelled: periodic acquisition (0x20xx..0x27xx, 0x2B32 ART, fetch 0xE000) raises
NotImplementedError, loudly, so a driver change to periodic mode is noticed; the heater's warming
of the sensor; alerts. Unknown commands are NACKed and set the status "command not processed" bit.
Fault injection (hw_sim/faults.py): ``power_on()``, and ``frozen``, under which a measurement
returns the bytes of the last one.
"""

import errno
from collections.abc import Callable

import numpy as np

_SINGLE_SHOT_NO_STRETCH_S = {0x2400: 15e-3, 0x240B: 6e-3, 0x2416: 4e-3}
_SINGLE_SHOT_STRETCH = frozenset((0x2C06, 0x2C0D, 0x2C10))
_PERIODIC_MSB = frozenset((0x20, 0x21, 0x22, 0x23, 0x27))
_CMD_ART = 0x2B32
_CMD_FETCH = 0xE000
_CMD_SOFT_RESET = 0x30A2
_CMD_BREAK = 0x3093
_CMD_HEATER_ON = 0x306D
_CMD_HEATER_OFF = 0x3066
_CMD_STATUS = 0xF32D
_CMD_CLEAR_STATUS = 0x3041
_CMD_SERIAL = 0x3780
_SOFT_RESET_TIME_S = 1.5e-3  # datasheet maximum; power-up (t_PU) is within it too
_TIME_TOLERANCE_S = 1e-9  # float sums of simulated time may miss an exact wait by a few ulps

# Status register bits (datasheet table "status register")
STATUS_ALERT_PENDING = 1 << 15
STATUS_HEATER_ON = 1 << 13
STATUS_RESET_DETECTED = 1 << 4
STATUS_COMMAND_FAILED = 1 << 1
_STATUS_AFTER_RESET = STATUS_ALERT_PENDING | STATUS_RESET_DETECTED
_STATUS_CLEARABLE = STATUS_ALERT_PENDING | (1 << 11) | (1 << 10) | STATUS_RESET_DETECTED


def crc8(data: bytes) -> int:
    """Sensirion CRC-8: poly 0x31, init 0xFF, no reflection, no final XOR (0xBEEF -> 0x92)."""
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x31) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc


def _word_with_crc(word: int) -> bytes:
    raw = word.to_bytes(2, "big")
    return raw + bytes((crc8(raw),))


def _nack(what: str) -> OSError:
    return OSError(errno.EREMOTEIO, f"SimSHT31 NACK: {what}")


class SimSHT31:
    """A simulated SHT31 at ``address``; ``read_truth()`` -> (temperature_c, rh_pct)."""

    BOOT_TIME_S = _SOFT_RESET_TIME_S
    """Power-up to first ACK, s."""

    def __init__(
        self,
        read_truth: Callable[[], tuple[float, float]],
        now_s: Callable[[], float],
        address: int = 0x44,
        rng: np.random.Generator | None = None,
        temp_noise_c: float = 0.02,
        rh_noise_pct: float = 0.1,
        serial_number: int = 0x1234ABCD,
    ) -> None:
        """``rng`` None: no noise (the *_noise_* standard deviations are then unused)."""
        self.address = address
        self._read_truth = read_truth
        self._now_s = now_s
        self._rng = rng
        self.temp_noise_c = temp_noise_c
        self.rh_noise_pct = rh_noise_pct
        self.serial_number = serial_number
        self.corrupt_crc = False
        """Fault injection: when True, measurement results carry a wrong temperature CRC."""
        self.frozen = False
        """Fault injection (``stuck``): measurements repeat the bytes of the last one."""
        self._last_measurement: bytes | None = None
        self.power_on()

    def power_on(self) -> None:
        """As after power-up: status "reset detected", heater off, no result pending."""
        self.status = _STATUS_AFTER_RESET
        self._busy_until_s = 0.0
        self._result: bytes | None = None
        self._ready_at_s = 0.0

    # --- SimI2CDevice ---------------------------------------------------------------------------

    def i2c_write(self, data: bytes) -> None:
        """A 16-bit command (an empty write is a probe)."""
        if self._busy_until_s:
            self._check_not_busy()
        if not data:
            return
        if len(data) != 2:
            self.status |= STATUS_COMMAND_FAILED
            raise _nack(f"command must be 2 bytes, got {data.hex()}")
        cmd = (data[0] << 8) | data[1]
        measure_s = _SINGLE_SHOT_NO_STRETCH_S.get(cmd)
        if measure_s is not None:
            self._measure(self._now_s() + measure_s)
        elif cmd in _SINGLE_SHOT_STRETCH:
            self._measure(0.0)
        elif cmd == _CMD_STATUS:
            self._set_result(_word_with_crc(self.status))
        elif cmd == _CMD_SERIAL:
            sn = self.serial_number
            self._set_result(_word_with_crc(sn >> 16) + _word_with_crc(sn & 0xFFFF))
        elif cmd == _CMD_HEATER_ON:
            self.status |= STATUS_HEATER_ON
        elif cmd == _CMD_HEATER_OFF:
            self.status &= ~STATUS_HEATER_ON
        elif cmd == _CMD_CLEAR_STATUS:
            self.status &= ~_STATUS_CLEARABLE
        elif cmd == _CMD_BREAK:
            self._result = None
        elif cmd == _CMD_SOFT_RESET:
            self.power_on()
            self._busy_until_s = self._now_s() + _SOFT_RESET_TIME_S
        elif (cmd >> 8) in _PERIODIC_MSB or cmd in (_CMD_ART, _CMD_FETCH):
            raise NotImplementedError(f"SimSHT31: periodic mode (0x{cmd:04x}) is not simulated")
        else:
            self.status |= STATUS_COMMAND_FAILED
            raise _nack(f"unknown command 0x{cmd:04x}")
        self.status &= ~STATUS_COMMAND_FAILED

    def i2c_read(self, n: int) -> bytes:
        """The pending result, once; NACK while measuring or when nothing is pending."""
        if self._busy_until_s:
            self._check_not_busy()
        result = self._result
        if result is None:
            raise _nack("no result pending")
        if self._ready_at_s and self._now_s() < self._ready_at_s - _TIME_TOLERANCE_S:
            raise _nack("measurement in progress")
        self._result = None
        # Past the result the chip stops driving SDA: the pull-ups read 0xFF.
        return result[:n] if len(result) >= n else result + b"\xff" * (n - len(result))

    # --- internals ------------------------------------------------------------------------------

    def _check_not_busy(self) -> None:
        if self._now_s() < self._busy_until_s - _TIME_TOLERANCE_S:
            raise _nack("busy after soft reset")
        self._busy_until_s = 0.0

    def _set_result(self, result: bytes, ready_at_s: float = 0.0) -> None:
        self._result = result
        self._ready_at_s = ready_at_s

    def _measure(self, ready_at_s: float) -> None:
        if self.frozen and self._last_measurement is not None:
            self._set_result(self._last_measurement, ready_at_s)
            return
        temperature_c, rh_pct = self._read_truth()
        if self._rng is not None:
            noise = self._rng.standard_normal(2)
            temperature_c += self.temp_noise_c * float(noise[0])
            rh_pct += self.rh_noise_pct * float(noise[1])
        s_t = min(max(round((temperature_c + 45.0) * 65535.0 / 175.0), 0), 0xFFFF)
        s_rh = min(max(round(rh_pct * 65535.0 / 100.0), 0), 0xFFFF)
        t_bytes = bytearray(_word_with_crc(s_t))
        if self.corrupt_crc:
            t_bytes[2] ^= 0x01
        self._last_measurement = bytes(t_bytes) + _word_with_crc(s_rh)
        self._set_result(self._last_measurement, ready_at_s)
