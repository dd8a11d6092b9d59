"""Which pressure is zero depth: measured at start-up, or the one kept from before a restart.

The daemon zeroes the depth sensor at start-up, on deck. If it restarts under water (a crash,
systemd restarting it), zeroing there would make the current depth "0" and move every depth limit
down with it; so the last zero is kept on disk with the wall-clock time it was taken, and reused
when the sensor plainly reads water. A kept zero too old to belong to the current dive is not
trusted over a reading that may just be the weather.
"""

from __future__ import annotations

from dataclasses import dataclass

STANDARD_ATMOSPHERE_PA = 101_325.0
# About 10 cm of water: more than the weather moves the air pressure between two dives.
UNDERWATER_MARGIN_PA = 1_000.0
# Above any sea-level air pressure ever recorded (108.4 kPa) less a margin: the sensor is wet.
MAX_AIR_PRESSURE_PA = 106_000.0
# A stale zero is replaced when the reading is less than this much water above 1013.25 hPa (m).
STALE_REZERO_WATER_M = 1.5


@dataclass(frozen=True)
class DepthZero:
    """The zero-depth pressure (Pa) and when it was taken (wall clock, Unix s; None: unknown)."""

    pressure_pa: float
    taken_unix_s: float | None

    def age_s(self, now_unix_s: float) -> float:
        """Seconds since the zero was taken (inf when unknown)."""
        return float("inf") if self.taken_unix_s is None else now_unix_s - self.taken_unix_s


@dataclass(frozen=True)
class ZeroChoice:
    zero: DepthZero
    keep: bool  # store it as the new saved zero
    note: str  # for the event log
    doubtful: bool = False  # no trustworthy zero: depth may be off by the weather


def choose_zero(
    measured_pa: float | None,
    saved: DepthZero | None,
    now_unix_s: float,
    stale_after_s: float,
    water_pa_per_m: float,
) -> ZeroChoice:
    """The zero given the start-up reading (Pa), the saved zero and the time now (Unix s).

    measured_pa None: no reading (the MS5837 did not answer at a start mid-dive). stale_after_s:
    a saved zero older than this cannot belong to the current dive (the pre-arm zero age limit
    plus the endurance hard limit). water_pa_per_m: rho g of the water.
    """
    if measured_pa is None:
        return _unmeasured(saved, now_unix_s, stale_after_s)
    fresh = DepthZero(measured_pa, now_unix_s)
    if saved is not None and measured_pa - saved.pressure_pa > UNDERWATER_MARGIN_PA:
        age_s = saved.age_s(now_unix_s)
        reads_m = (measured_pa - STANDARD_ATMOSPHERE_PA) / water_pa_per_m
        if age_s <= stale_after_s:
            return ZeroChoice(
                saved,
                keep=False,
                note=f"started under water ({measured_pa:.0f} Pa): kept the saved zero "
                f"{saved.pressure_pa:.0f} Pa",
            )
        if reads_m < STALE_REZERO_WATER_M:
            return ZeroChoice(
                fresh,
                keep=True,
                note=f"saved zero {saved.pressure_pa:.0f} Pa (age {_hours(age_s)}) is stale "
                f"and the reading is {reads_m:.2f} m of water above 1013.25 hPa at most: "
                f"re-zeroed at {measured_pa:.0f} Pa (the weather changed, not the depth)",
            )
        return ZeroChoice(
            saved,
            keep=False,
            doubtful=True,
            note=f"saved zero {saved.pressure_pa:.0f} Pa (age {_hours(age_s)}) is stale but "
            f"the reading "
            f"{measured_pa:.0f} Pa is {reads_m:.2f} m of water: kept the old zero",
        )
    if saved is None and measured_pa > MAX_AIR_PRESSURE_PA:
        return ZeroChoice(
            DepthZero(STANDARD_ATMOSPHERE_PA, None),
            keep=False,
            doubtful=True,
            note=(
                f"{measured_pa:.0f} Pa is water, not air, and no zero is saved: assuming "
                f"{STANDARD_ATMOSPHERE_PA:.0f} Pa; zero at the surface with zero-depth"
            ),
        )
    return ZeroChoice(fresh, keep=True, note=f"depth zeroed at {measured_pa:.0f} Pa")


def _unmeasured(saved: DepthZero | None, now_unix_s: float, stale_after_s: float) -> ZeroChoice:
    """With no start-up reading: the saved zero (doubtful if stale), else the standard
    atmosphere (most weather is within 3 kPa of it: 0.3 m of water); nothing is kept."""
    if saved is None:
        return ZeroChoice(
            DepthZero(STANDARD_ATMOSPHERE_PA, None),
            keep=False,
            doubtful=True,
            note=f"no start-up reading and no zero saved: assuming {STANDARD_ATMOSPHERE_PA:.0f} Pa",
        )
    age_s = saved.age_s(now_unix_s)
    stale = age_s > stale_after_s
    return ZeroChoice(
        saved,
        keep=False,
        doubtful=stale,
        note=f"no start-up reading: kept the saved zero {saved.pressure_pa:.0f} Pa"
        + (f" (stale: age {_hours(age_s)})" if stale else ""),
    )


def _hours(age_s: float) -> str:
    return "unknown" if age_s == float("inf") else f"{age_s / 3600.0:.1f} h"
