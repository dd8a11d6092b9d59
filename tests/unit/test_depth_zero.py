"""Zero depth at start-up: measured on deck, kept across a restart under water, never made up."""

from __future__ import annotations

from pathlib import Path

import pytest

from zodiaq_fw.control.depth_zero import STANDARD_ATMOSPHERE_PA, DepthZero, choose_zero
from zodiaq_fw.hal import read_saved_zero, save_zero

NOW_S = 1_800_000_000.0  # Unix s
HOUR_S = 3600.0
STALE_S = 7 * HOUR_S  # zero_max_age_s (6 h) + endurance_hard_s (1 h)
WATER_PA_PER_M = 997.0 * 9.80665


def choose(measured_pa: float | None, saved: DepthZero | None):  # type: ignore[no-untyped-def]
    return choose_zero(measured_pa, saved, NOW_S, STALE_S, WATER_PA_PER_M)


def test_on_deck_the_reading_is_the_zero_and_is_kept() -> None:
    # The weather moved 4 hPa since the last dive: still air.
    choice = choose(100_900.0, DepthZero(101_300.0, NOW_S - HOUR_S))
    assert (choice.zero, choice.keep, choice.doubtful) == (
        DepthZero(100_900.0, NOW_S),
        True,
        False,
    )


def test_restart_under_water_keeps_the_saved_zero() -> None:
    saved = DepthZero(101_325.0, NOW_S - HOUR_S)
    choice = choose(111_100.0, saved)  # 1 m of water over the sensor
    assert (choice.zero, choice.keep) == (saved, False)
    assert "under water" in choice.note


def test_under_water_with_no_saved_zero_assumes_the_standard_atmosphere() -> None:
    choice = choose(120_000.0, None)
    assert (choice.zero.pressure_pa, choice.keep, choice.doubtful) == (
        STANDARD_ATMOSPHERE_PA,
        False,
        True,
    )


def test_a_day_old_zero_and_higher_weather_re_zeroes() -> None:
    # The case: started in air a day later with the weather 11.75 hPa higher.
    saved = DepthZero(101_325.0, NOW_S - 24 * HOUR_S)
    choice = choose(101_325.0 + 1175.0, saved)
    assert (choice.zero, choice.keep) == (DepthZero(102_500.0, NOW_S), True), choice
    assert "stale" in choice.note


def test_a_stale_zero_is_kept_when_the_reading_is_deep_water() -> None:
    saved = DepthZero(101_325.0, NOW_S - 24 * HOUR_S)
    measured = STANDARD_ATMOSPHERE_PA + 2.0 * WATER_PA_PER_M  # 2 m of water
    choice = choose(measured, saved)
    assert (choice.zero, choice.keep, choice.doubtful) == (saved, False, True), choice


def test_a_zero_of_unknown_age_is_stale() -> None:
    choice = choose(101_325.0 + 1175.0, DepthZero(101_325.0, None))
    assert choice.keep and "unknown" in choice.note


@pytest.mark.parametrize(
    ("age_s", "doubtful"), [(HOUR_S, False), (24 * HOUR_S, True), (None, True)]
)
def test_with_no_reading_the_saved_zero_is_kept_doubtful_once_stale(
    age_s: float | None, doubtful: bool
) -> None:
    """A start mid-dive with the MS5837 dead: nothing to compare the saved zero with."""
    saved = DepthZero(100_800.0, None if age_s is None else NOW_S - age_s)
    choice = choose(None, saved)
    assert (choice.zero, choice.keep, choice.doubtful) == (saved, False, doubtful), choice
    assert "no start-up reading" in choice.note


def test_with_no_reading_and_no_saved_zero_the_standard_atmosphere_is_assumed() -> None:
    choice = choose(None, None)
    assert (choice.zero.pressure_pa, choice.keep, choice.doubtful) == (
        STANDARD_ATMOSPHERE_PA,
        False,
        True,
    )


@pytest.mark.parametrize("content", ["", "abc", "nan", "1e999", "-5", "101325 abc"])
def test_a_damaged_zero_file_is_no_zero(tmp_path: Path, content: str) -> None:
    path = tmp_path / "zero"
    path.write_text(content)
    assert read_saved_zero(path) is None
    assert read_saved_zero(tmp_path / "missing") is None


def test_saved_zero_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "state" / "zero"
    save_zero(path, DepthZero(101_234.56, NOW_S))
    assert read_saved_zero(path) == DepthZero(pytest.approx(101_234.6), NOW_S)
    assert not any(p.name.endswith(".tmp") for p in path.parent.iterdir())
    path.write_text("101300.0\n")  # the format before times were kept
    assert read_saved_zero(path) == DepthZero(101_300.0, None)
