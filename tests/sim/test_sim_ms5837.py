"""SimMS5837 against the datasheet: test vectors, PROM CRC-4, conversion timing, both models.

The forward compensation and the CRC-4 are written here again from docs/hardware.md section 3,
independently of hw_sim, so a mistake on one side does not hide on the other.
"""

import errno

import numpy as np
import pytest

from hw_sim.chips.ms5837 import SimMS5837
from hw_sim.i2c_bus import SimI2CBus

ADDR = 0x76
C_30BA = (34982, 36352, 20328, 22354, 26646, 26146)
C_02BA = (46372, 43981, 29059, 27842, 31553, 28165)
OSR_8192_D1, OSR_8192_D2 = 0x4A, 0x5A
T_CONV_8192_S = 18.08e-3  # datasheet maximum


class FakeClock:
    def __init__(self) -> None:
        self.t_s = 0.0

    def now_s(self) -> float:
        return self.t_s


def forward_int(model: str, c: tuple[int, ...], d1: int, d2: int) -> tuple[int, int]:
    """First-order datasheet compensation in integer arithmetic: (P, TEMP) in datasheet units."""
    dt = d2 - c[4] * 2**8
    temp = 2000 + (dt * c[5] >> 23)
    if model == "30BA":
        off = c[1] * 2**16 + (c[3] * dt >> 7)
        sens = c[0] * 2**15 + (c[2] * dt >> 8)
        return ((d1 * sens >> 21) - off) >> 13, temp
    off = c[1] * 2**17 + (c[3] * dt >> 6)
    sens = c[0] * 2**16 + (c[2] * dt >> 7)
    return ((d1 * sens >> 21) - off) >> 15, temp


def forward_real(model: str, c: tuple[int, ...], d1: int, d2: int) -> tuple[float, float]:
    """First + second order compensation in real arithmetic: (pressure_pa, temperature_c)."""
    c1, c2, c3, c4, c5, c6 = c
    dt = d2 - c5 * 256
    temp = 2000 + dt * c6 / 2**23
    if model == "30BA":
        off = c2 * 2**16 + c4 * dt / 2**7
        sens = c1 * 2**15 + c3 * dt / 2**8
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
        p = (d1 * (sens - sensi) / 2**21 - (off - offi)) / 2**13
        return p * 10.0, (temp - ti) / 100.0  # 0.1 mbar -> Pa
    off = c2 * 2**17 + c4 * dt / 2**6
    sens = c1 * 2**16 + c3 * dt / 2**7
    ti = offi = sensi = 0.0
    if temp < 2000:
        ti = 11 * dt**2 / 2**35
        offi = 31 * (temp - 2000) ** 2 / 2**3
        sensi = 63 * (temp - 2000) ** 2 / 2**5
    p = (d1 * (sens - sensi) / 2**21 - (off - offi)) / 2**15
    return p, (temp - ti) / 100.0  # 0.01 mbar = 1 Pa


def crc4(words: list[int]) -> int:
    n = [words[0] & 0x0FFF, *words[1:7], 0]
    rem = 0
    for word in n:
        for byte in (word >> 8, word & 0xFF):
            rem ^= byte
            for _ in range(8):
                rem = (rem << 1) ^ 0x3000 if rem & 0x8000 else rem << 1
    return (rem >> 12) & 0xF


def make(
    model: str = "30BA", truth=(399980.0, 19.81), **kwargs
) -> tuple[SimI2CBus, SimMS5837, FakeClock, list]:
    clock = FakeClock()
    state = list(truth)
    chip = SimMS5837(lambda: (state[0], state[1]), clock.now_s, model=model, **kwargs)
    bus = SimI2CBus()
    bus.attach(chip)
    return bus, chip, clock, state


def read_prom(bus: SimI2CBus) -> list[int]:
    words = []
    for i in range(7):
        msb, lsb = bus.read_i2c_block_data(ADDR, 0xA0 + 2 * i, 2)
        words.append(msb << 8 | lsb)
    return words


def convert(bus: SimI2CBus, clock: FakeClock, cmd: int, wait_s: float = T_CONV_8192_S) -> int:
    bus.write_byte(ADDR, cmd)
    clock.t_s += wait_s
    b = bus.read_i2c_block_data(ADDR, 0x00, 3)
    return b[0] << 16 | b[1] << 8 | b[2]


def test_forward_helpers_reproduce_the_datasheet_vectors() -> None:
    # Guards the test's own formulas: 3999.8 mbar / 19.81 C and 1100.02 mbar / 20.00 C.
    assert forward_int("30BA", C_30BA, 4958179, 6815414) == (39998, 1981)
    assert forward_int("02BA", C_02BA, 6465444, 8077636) == (110002, 2000)


@pytest.mark.parametrize(
    "model, coefficients, version", [("30BA", C_30BA, 0x1A), ("02BA", C_02BA, 0x00)]
)
def test_prom_holds_test_vector_with_valid_crc_and_version(model, coefficients, version) -> None:
    bus, _, _, _ = make(model)
    words = read_prom(bus)
    assert tuple(words[1:]) == coefficients, f"want C1..C6 {coefficients}, got {words[1:]}"
    assert crc4(words) == words[0] >> 12, f"CRC-4 {crc4(words):#x} != stored {words[0] >> 12:#x}"
    assert (words[0] >> 5) & 0x7F == version, f"want version {version:#x}, got {words[0]:#06x}"


def test_custom_prom_gets_a_valid_crc_and_corruption_breaks_it() -> None:
    bus, chip, _, _ = make(prom=(40000, 35000, 21000, 23000, 27000, 26000))
    words = read_prom(bus)
    assert crc4(words) == words[0] >> 12
    chip.corrupt_prom = True
    words = read_prom(bus)
    assert crc4(words) != words[0] >> 12, f"corrupt PROM still passes the CRC: {words}"


def test_prom_word_7_and_unknown_commands_nack() -> None:
    bus, _, _, _ = make()
    for cmd in (0xAE, 0x41, 0x4C, 0x33):
        with pytest.raises(OSError):
            bus.read_i2c_block_data(ADDR, cmd, 2)


def test_datasheet_truth_30ba_gives_the_test_vector_counts() -> None:
    bus, _, clock, _ = make("30BA", truth=(399980.0, 19.81))
    d1 = convert(bus, clock, OSR_8192_D1)
    d2 = convert(bus, clock, OSR_8192_D2)
    # D2: the datasheet floors TEMP to 0.01 C (its 19.81 C is really 19.814 C), so the counts may
    # differ by up to one TEMP step, 2^23 / C6 = 321 counts; D1 then follows within a P step.
    assert abs(d2 - 6815414) <= 2**23 / C_30BA[5], f"want D2 ~6815414, got {d2}"
    assert abs(d1 - 4958179) <= 16, f"want D1 ~4958179, got {d1}"
    assert forward_int("30BA", C_30BA, d1, d2) in (
        (39998, 1981),
        (39997, 1980),
        (39998, 1980),
        (39997, 1981),
    )
    pressure_pa, temperature_c = forward_real("30BA", C_30BA, d1, d2)
    # one D1 count is 0.67 Pa and one D2 count 0.03 mC here; rounding costs half of that
    assert abs(pressure_pa - 399980.0) < 0.5, f"want 399980 Pa, got {pressure_pa:.2f}"
    assert abs(temperature_c - 19.81) < 2e-5, f"want 19.81 C, got {temperature_c:.6f}"


@pytest.mark.parametrize(
    "model, coefficients, d1, d2",
    [
        ("30BA", C_30BA, 4958179, 6815414),
        ("02BA", C_02BA, 6465444, 8077636),
    ],
)
def test_exact_truth_of_the_test_vector_round_trips_to_its_counts(
    model, coefficients, d1, d2
) -> None:
    truth = forward_real(model, coefficients, d1, d2)
    bus, _, clock, _ = make(model, truth=truth)
    got = (convert(bus, clock, OSR_8192_D1), convert(bus, clock, OSR_8192_D2))
    assert abs(got[0] - d1) <= 1 and abs(got[1] - d2) <= 1, f"want ({d1}, {d2}), got {got}"


@pytest.mark.parametrize(
    "model, pressure_pa, temperature_c",
    [
        ("30BA", 120000.0, 4.0),  # cold water: second order, TEMP < 20 C
        ("30BA", 250000.0, 28.0),  # warm: the TEMP >= 20 C branch
        ("30BA", 101325.0, -20.0),  # below -15 C: the extra 30BA terms
        ("02BA", 103000.0, 4.0),
        ("02BA", 99000.0, 26.0),
    ],
)
def test_round_trip_through_second_order(model, pressure_pa, temperature_c) -> None:
    bus, _, clock, _ = make(model, truth=(pressure_pa, temperature_c))
    coefficients = C_30BA if model == "30BA" else C_02BA
    d1 = convert(bus, clock, OSR_8192_D1)
    d2 = convert(bus, clock, OSR_8192_D2)
    got_p, got_t = forward_real(model, coefficients, d1, d2)
    assert abs(got_p - pressure_pa) < 1.0, f"want {pressure_pa} Pa, got {got_p:.2f}"
    assert abs(got_t - temperature_c) < 5e-4, f"want {temperature_c} C, got {got_t:.5f}"


def test_cold_water_counts_need_the_second_order() -> None:
    # At 4 C the 30BA's second-order terms shift TEMP by ~0.9 C and P by ~420 Pa (4 cm of water):
    # a simulator that inverted only the first order would be caught here.
    bus, _, clock, _ = make("30BA", truth=(120000.0, 4.0))
    d1 = convert(bus, clock, OSR_8192_D1)
    d2 = convert(bus, clock, OSR_8192_D2)
    p_first, temp_first = forward_int("30BA", C_30BA, d1, d2)
    assert abs(temp_first / 100.0 - 4.0) > 0.5, f"first-order TEMP {temp_first} too close to 4 C"
    assert abs(p_first * 10.0 - 120000.0) > 200.0, f"first-order P {p_first} too close"


def test_adc_read_before_conversion_done_gives_0_and_spoils_it() -> None:
    bus, _, clock, _ = make()
    assert convert(bus, clock, OSR_8192_D1, wait_s=17e-3) == 0
    clock.t_s += 5e-3  # now long done, but the early read spoiled the result
    assert bus.read_i2c_block_data(ADDR, 0x00, 3) == [0, 0, 0]


def test_adc_result_reads_once() -> None:
    bus, _, clock, _ = make()
    assert convert(bus, clock, OSR_8192_D1) > 0
    assert bus.read_i2c_block_data(ADDR, 0x00, 3) == [0, 0, 0], "a second read must give 0"


@pytest.mark.parametrize(
    "osr_index, t_conv_s", list(enumerate((0.60e-3, 1.17e-3, 2.28e-3, 4.54e-3, 9.04e-3, 18.08e-3)))
)
def test_conversion_time_per_osr(osr_index, t_conv_s) -> None:
    bus, _, clock, _ = make()
    assert convert(bus, clock, 0x40 + 2 * osr_index, wait_s=t_conv_s * 0.95) == 0
    assert convert(bus, clock, 0x50 + 2 * osr_index, wait_s=t_conv_s) > 0


def test_truth_is_sampled_at_the_convert_command() -> None:
    bus, _, clock, state = make(truth=(150000.0, 15.0))
    bus.write_byte(ADDR, OSR_8192_D2)
    state[1] = 25.0  # changes during the conversion do not count
    clock.t_s += T_CONV_8192_S
    b = bus.read_i2c_block_data(ADDR, 0x00, 3)
    d2 = b[0] << 16 | b[1] << 8 | b[2]
    d1 = convert(bus, clock, OSR_8192_D1)
    _, temperature_c = forward_real("30BA", C_30BA, d1, d2)
    assert abs(temperature_c - 15.0) < 1e-3, f"want 15 C (at the command), got {temperature_c}"


def test_reset_nacks_for_2_8_ms() -> None:
    bus, _, clock, _ = make()
    bus.write_byte(ADDR, 0x1E)
    clock.t_s += 2.0e-3
    with pytest.raises(OSError) as info:
        bus.read_i2c_block_data(ADDR, 0xA2, 2)
    assert info.value.errno == errno.EREMOTEIO
    clock.t_s += 1.0e-3
    assert bus.read_i2c_block_data(ADDR, 0xA2, 2) == [C_30BA[0] >> 8, C_30BA[0] & 0xFF]


def test_pressure_noise_comes_from_the_injected_generator() -> None:
    bus, _, clock, _ = make(
        truth=(200000.0, 15.0), rng=np.random.default_rng(7), pressure_noise_pa=20.0
    )
    d2 = convert(bus, clock, OSR_8192_D2)
    pressures = [
        forward_real("30BA", C_30BA, convert(bus, clock, OSR_8192_D1), d2)[0] for _ in range(400)
    ]
    std = float(np.std(pressures))
    assert 16.0 < std < 24.0, f"want noise std ~20 Pa, got {std:.1f}"
    assert abs(float(np.mean(pressures)) - 200000.0) < 4.0
