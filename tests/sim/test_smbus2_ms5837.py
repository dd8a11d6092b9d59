"""An MS5837-30BA driver of the test's own, using only smbus2's documented API, on SimI2CBus.

The driver (reset, PROM with CRC-4, OSR 8192 conversions, ADC read, first- and second-order
compensation) is written here from the MS5837-30BA datasheet as docs/hardware.md section 3
summarises it, independently of zodiaq_fw and of hw_sim's inverse. It must read the simulated
chip within 1 Pa of the truth at 0, 1 and 29 m, in simulated time.
"""

from collections.abc import Callable
from dataclasses import dataclass

import pytest
import smbus2
from smbus2 import i2c_msg

from hw_sim.chips.ms5837 import SimMS5837
from hw_sim.i2c_bus import SimI2CBus

ADDR = 0x76
SURFACE_PA = 101_325.0
RHO_KGM3 = 997.0
G_MPS2 = 9.80665

CMD_RESET = 0x1E
CMD_PROM = 0xA0  # + 2 i, i = 0..6
CMD_D1_OSR8192 = 0x4A
CMD_D2_OSR8192 = 0x5A
CMD_ADC_READ = 0x00
RESET_WAIT_S = 10e-3  # hardware.md: "wait ~10 ms"
CONVERSION_OSR8192_S = 18.08e-3  # datasheet maximum
VERSION_30BA = 0x1A


@dataclass
class FakeClock:
    """Simulated seconds: the chip reads ``now_s``; the driver's sleeps advance it."""

    now_s: float = 0.0

    def now(self) -> float:
        return self.now_s

    def sleep(self, dt_s: float) -> None:
        self.now_s += dt_s


class Smbus2MS5837:
    """MS5837-30BA over any smbus2.SMBus-like ``bus``: write_byte, read_i2c_block_data, i2c_rdwr."""

    def __init__(
        self,
        bus: smbus2.SMBus,
        sleep: Callable[[float], None],
        prom_via_rdwr: bool = False,
    ) -> None:
        self.bus = bus
        self.sleep = sleep
        self.prom_via_rdwr = prom_via_rdwr
        self.c: list[int] = []

    def init(self) -> None:
        self.bus.write_byte(ADDR, CMD_RESET)
        self.sleep(RESET_WAIT_S)
        words = [self._prom_word(i) for i in range(7)]
        if crc4(words) != words[0] >> 12:
            raise OSError(f"MS5837 PROM CRC mismatch: {crc4(words)} != {words[0] >> 12}")
        if (words[0] >> 5) & 0x7F != VERSION_30BA:
            raise OSError(f"MS5837 is not a 30BA: version {(words[0] >> 5) & 0x7F:#x}")
        self.c = words

    def _prom_word(self, i: int) -> int:
        cmd = CMD_PROM + 2 * i
        if self.prom_via_rdwr:
            read = i2c_msg.read(ADDR, 2)
            self.bus.i2c_rdwr(i2c_msg.write(ADDR, [cmd]), read)
            return int.from_bytes(bytes(read), "big")
        msb, lsb = self.bus.read_i2c_block_data(ADDR, cmd, 2)
        return msb << 8 | lsb

    def _convert(self, cmd: int) -> int:
        self.bus.write_byte(ADDR, cmd)
        self.sleep(CONVERSION_OSR8192_S)
        counts = int.from_bytes(bytes(self.bus.read_i2c_block_data(ADDR, CMD_ADC_READ, 3)), "big")
        if counts == 0:
            raise OSError("MS5837 ADC read 0: conversion not finished")
        return counts

    def read(self) -> tuple[float, float]:
        """(pressure_pa, temperature_c)."""
        d1 = self._convert(CMD_D1_OSR8192)
        d2 = self._convert(CMD_D2_OSR8192)
        return compensate_30ba(self.c, d1, d2)


def crc4(words: list[int]) -> int:
    n = [words[0] & 0x0FFF, *words[1:7], 0]
    rem = 0
    for word in n:
        for byte in (word >> 8, word & 0xFF):
            rem ^= byte
            for _ in range(8):
                rem = ((rem << 1) ^ 0x3000) if rem & 0x8000 else (rem << 1)
    return (rem >> 12) & 0xF


def compensate_30ba(c: list[int], d1: int, d2: int) -> tuple[float, float]:
    """Datasheet first + second order, in real arithmetic (the integer form floors to 10 Pa)."""
    dt = d2 - c[5] * 2**8
    temp = 2000 + dt * c[6] / 2**23
    off = c[2] * 2**16 + c[4] * dt / 2**7
    sens = c[1] * 2**15 + c[3] * dt / 2**8
    if temp < 2000:
        ti = 3 * dt**2 / 2**33
        offi = 3 * (temp - 2000) ** 2 / 2
        sensi = 5 * (temp - 2000) ** 2 / 2**3
        if temp < -1500:
            offi += 7 * (temp + 1500) ** 2
            sensi += 4 * (temp + 1500) ** 2
    else:
        ti = 2 * dt**2 / 2**37
        offi = (temp - 2000) ** 2 / 2**4
        sensi = 0.0
    p_01mbar = (d1 * (sens - sensi) / 2**21 - (off - offi)) / 2**13
    return p_01mbar * 10.0, (temp - ti) / 100.0


@pytest.mark.parametrize("prom_via_rdwr", [False, True], ids=["read_i2c_block_data", "i2c_rdwr"])
@pytest.mark.parametrize(
    ("depth_m", "temperature_c"),
    [(0.0, 24.0), (1.0, 18.5), (29.0, 4.0)],
    ids=["0m", "1m", "29m"],
)
def test_smbus2_driver_reads_the_simulated_ms5837_within_1_pa(
    depth_m: float, temperature_c: float, prom_via_rdwr: bool
) -> None:
    clock = FakeClock()
    truth_pa = SURFACE_PA + RHO_KGM3 * G_MPS2 * depth_m
    bus = SimI2CBus()
    bus.attach(SimMS5837(lambda: (truth_pa, temperature_c), clock.now))
    driver = Smbus2MS5837(bus, clock.sleep, prom_via_rdwr)  # type: ignore[arg-type]
    driver.init()
    pressure_pa, got_c = driver.read()
    assert abs(pressure_pa - truth_pa) <= 1.0, f"want {truth_pa:.2f} Pa +- 1, got {pressure_pa:.2f}"
    assert abs(got_c - temperature_c) <= 0.01, f"want {temperature_c} C +- 0.01, got {got_c:.4f}"
    # reset 1 + PROM 7 x (1 + 2) + 2 x (convert 1 + ADC command 1 + 3) = 32 bytes on the wire
    assert bus.total_bytes == 32, f"want 32 payload bytes, got {bus.total_bytes}"
    assert clock.now_s == pytest.approx(RESET_WAIT_S + 2 * CONVERSION_OSR8192_S)


def test_smbus2_driver_sees_the_chip_busy_after_reset() -> None:
    # Without the wait after reset the chip NACKs: OSError errno 121, as on the Pi.
    clock = FakeClock()
    bus = SimI2CBus()
    bus.attach(SimMS5837(lambda: (SURFACE_PA, 20.0), clock.now))
    driver = Smbus2MS5837(bus, lambda dt_s: None)  # type: ignore[arg-type]
    with pytest.raises(OSError) as info:
        driver.init()
    assert info.value.errno == 121, f"want EREMOTEIO (121), got {info.value.errno}"
