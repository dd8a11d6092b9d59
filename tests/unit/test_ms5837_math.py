"""MS5837 pure maths: datasheet test vectors, CRC-4, second-order branches, timing, depth."""

import pytest

from zodiaq_fw.drivers.ms5837 import MS5837, compensate, conversion_time_s, crc4
from zodiaq_fw.errors import ConfigError

# MS5837-30BA datasheet example (hardware.md section 3): 3999.8 mbar, 19.81 C.
PROM_30BA = (0x9340, 34982, 36352, 20328, 22354, 26646, 26146)  # C0: CRC 0x9, version 0x1A
D1_30BA, D2_30BA = 4958179, 6815414
# MS5837-02BA (same example as the MS5637-02BA datasheet): dT = 68, TEMP = 2000,
# OFF = 5764707214, SENS = 3039050829 -> P = 110002 (1100.02 mbar), 20.00 C.
PROM_02BA = (0x0000, 46372, 43981, 29059, 27842, 31553, 28165)
D1_02BA, D2_02BA = 6465444, 8077636


class FakeUntouchedBus:
    """A bus these pure tests must never use."""

    def write_byte(self, i2c_addr: int, value: int) -> None:
        raise AssertionError("bus touched")

    def read_i2c_block_data(self, i2c_addr: int, register: int, length: int) -> list[int]:
        raise AssertionError("bus touched")


def _an520_crc4(words: list[int]) -> int:
    """TE application note AN520's CRC-4 loop over 8 words, without any masking."""
    rem = 0
    for cnt in range(16):
        rem ^= (words[cnt >> 1] & 0xFF) if cnt % 2 else (words[cnt >> 1] >> 8)
        for _ in range(8):
            rem = ((rem << 1) ^ 0x3000) if rem & 0x8000 else (rem << 1)
    return (rem >> 12) & 0xF


def _trunc_div(a: int, b: int) -> int:
    """C integer division (truncates toward zero), as the datasheet's int32/int64 code does."""
    q = abs(a) // b
    return q if a >= 0 else -q


def _datasheet_integer(model: str, c: tuple[int, ...], d1: int, d2: int) -> tuple[int, float]:
    """The datasheets' integer flow: (pressure_pa, truncated as they do it; temperature_c)."""
    c1, c2, c3, c4, c5, c6 = c[1:7]
    dt = d2 - c5 * 256
    temp = 2000 + _trunc_div(dt * c6, 2**23)
    if model == "30BA":
        off = c2 * 2**16 + _trunc_div(c4 * dt, 2**7)
        sens = c1 * 2**15 + _trunc_div(c3 * dt, 2**8)
        if temp < 2000:
            ti = _trunc_div(3 * dt * dt, 2**33)
            offi = _trunc_div(3 * (temp - 2000) ** 2, 2)
            sensi = _trunc_div(5 * (temp - 2000) ** 2, 8)
            if temp < -1500:
                offi += 7 * (temp + 1500) ** 2
                sensi += 4 * (temp + 1500) ** 2
        else:
            ti = _trunc_div(2 * dt * dt, 2**37)
            offi = _trunc_div((temp - 2000) ** 2, 16)
            sensi = 0
        p = _trunc_div(_trunc_div(d1 * (sens - sensi), 2**21) - (off - offi), 2**13)
        return p * 10, (temp - ti) / 100
    off = c2 * 2**17 + _trunc_div(c4 * dt, 2**6)
    sens = c1 * 2**16 + _trunc_div(c3 * dt, 2**7)
    ti = offi = sensi = 0
    if temp < 2000:
        ti = _trunc_div(11 * dt * dt, 2**35)
        offi = _trunc_div(31 * (temp - 2000) ** 2, 8)
        sensi = _trunc_div(63 * (temp - 2000) ** 2, 32)
    p = _trunc_div(_trunc_div(d1 * (sens - sensi), 2**21) - (off - offi), 2**15)
    return p, (temp - ti) / 100


def _d2_for(prom: tuple[int, ...], temp_c: float) -> int:
    """Raw D2 giving first-order temperature ``temp_c`` with this PROM."""
    return int(prom[5] * 256 + (temp_c * 100 - 2000) * 2**23 / prom[6])


def test_30ba_datasheet_vector() -> None:
    pressure_pa, temperature_c = compensate("30BA", PROM_30BA, D1_30BA, D2_30BA)
    # The datasheet truncates to 0.1 mbar (10 Pa): 3999.8 mbar means [399980, 399990) Pa.
    assert 399980.0 <= pressure_pa < 399990.0, f"want 3999.8 mbar, got {pressure_pa / 100} mbar"
    assert temperature_c == pytest.approx(19.81, abs=0.005), f"want 19.81 C, got {temperature_c}"


def test_02ba_datasheet_vector() -> None:
    pressure_pa, temperature_c = compensate("02BA", PROM_02BA, D1_02BA, D2_02BA)
    assert 110002.0 <= pressure_pa < 110003.0, f"want 1100.02 mbar, got {pressure_pa / 100} mbar"
    assert temperature_c == pytest.approx(20.00, abs=0.005), f"want 20.00 C, got {temperature_c}"


def test_models_differ_on_same_raw_values() -> None:
    p30, _ = compensate("30BA", PROM_30BA, D1_30BA, D2_30BA)
    p02, _ = compensate("02BA", PROM_30BA, D1_30BA, D2_30BA)
    assert abs(p30 - p02) > 100_000, f"want the 02BA formula to differ, got {p30} vs {p02}"


@pytest.mark.parametrize("model,prom", [("30BA", PROM_30BA), ("02BA", PROM_02BA)])
@pytest.mark.parametrize("temp_c", [-25.0, -10.0, 10.0, 19.5, 20.5, 45.0, 70.0])
@pytest.mark.parametrize("d1", [3_000_000, 4_958_179, 8_000_000])
def test_second_order_branches_match_datasheet_integer_flow(
    model: str, prom: tuple[int, ...], temp_c: float, d1: int
) -> None:
    # -25 C hits the 30BA's "< -15 C" extra terms, -10..19.5 C the "< 20 C" branch, 20.5..70 C
    # the 30BA's high branch and the 02BA's no-correction case. Each correction is far larger
    # than the tolerance, so a wrong coefficient or power of two fails here.
    d2 = _d2_for(prom, temp_c)
    pressure_pa, temperature_c = compensate(model, prom, d1, d2)
    want_pa, want_c = _datasheet_integer(model, prom, d1, d2)
    step_pa = 10.0 if model == "30BA" else 1.0  # the integer flow's output resolution
    assert abs(pressure_pa - want_pa) <= step_pa + 0.5, f"want {want_pa} Pa, got {pressure_pa}"
    assert abs(temperature_c - want_c) <= 0.015, f"want {want_c} C, got {temperature_c}"


def test_30ba_second_order_is_applied_when_cold() -> None:
    d2 = _d2_for(PROM_30BA, -25.0)
    _, temperature_c = compensate("30BA", PROM_30BA, D1_30BA, d2)
    # First order alone would say -25.0 C; Ti = 3 dT^2 / 2^33 is ~0.8 C here.
    assert temperature_c < -25.5, f"want second-order correction below -25.5 C, got {temperature_c}"


def test_compensate_rejects_unknown_model() -> None:
    with pytest.raises(ConfigError, match="30BA"):
        compensate("10BA", PROM_30BA, D1_30BA, D2_30BA)


def test_crc4_reference_loop_matches_an520_example() -> None:
    # Guards the reference used below: AN520's published example has CRC 0xB.
    words = [0x3132, 0x3334, 0x3536, 0x3738, 0x3940, 0x4142, 0x4344, 0x4500]
    assert _an520_crc4(words) == 0xB


def test_crc4_of_known_prom() -> None:
    assert crc4(PROM_30BA) == 0x9, f"want 0x9, got {crc4(PROM_30BA):#x}"
    masked = [PROM_30BA[0] & 0x0FFF, *PROM_30BA[1:], 0]
    assert crc4(PROM_30BA) == _an520_crc4(masked)


def test_crc4_ignores_crc_nibble_and_word_7() -> None:
    base = crc4(PROM_30BA)
    assert crc4((PROM_30BA[0] & 0x0FFF, *PROM_30BA[1:])) == base
    assert crc4((*PROM_30BA, 0xBEEF)) == base


def test_crc4_detects_every_single_bit_flip() -> None:
    base = crc4(PROM_30BA)
    undetected = []
    for word in range(7):
        for bit in range(12 if word == 0 else 16):
            flipped = list(PROM_30BA)
            flipped[word] ^= 1 << bit
            if crc4(flipped) == base:
                undetected.append((word, bit))
    assert undetected == [], f"want every flip detected, got undetected {undetected}"


def test_conversion_times_are_datasheet_maxima() -> None:
    want_ms = {256: 0.60, 512: 1.17, 1024: 2.28, 2048: 4.54, 4096: 9.04, 8192: 18.08}
    got_ms = {osr: round(conversion_time_s(osr) * 1e3, 2) for osr in want_ms}
    assert got_ms == want_ms
    assert MS5837(bus=FakeUntouchedBus(), osr=8192).conversion_time_s == pytest.approx(18.08e-3)
    with pytest.raises(ConfigError, match="osr"):
        conversion_time_s(300)


def test_constructor_rejects_bad_config_naming_the_part() -> None:
    with pytest.raises(ConfigError, match=r"MS5837 @0x76 on i2c-1: model"):
        MS5837(bus=FakeUntouchedBus(), model="05BA")
    with pytest.raises(ConfigError, match=r"MS5837 @0x77 on i2c-3: osr"):
        MS5837(bus=FakeUntouchedBus(), address=0x77, bus_name="i2c-3", osr=100)
