"""The direct motor writer's register arithmetic (zodiaq_fw/drivers/motors.py)."""

from __future__ import annotations

import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st

from zodiaq_fw.drivers.motors import MERGE_GAP_BYTES, changed_runs, input_registers


def _words(registers: bytes) -> tuple[int, ...]:
    return struct.unpack("<HHHH", registers)  # IN+ ON, OFF, IN- ON, OFF


def test_input_registers_as_dcmotor_sets_them() -> None:
    assert _words(input_registers(0.0)) == (0x1000, 0, 0x1000, 0), "0 brakes: both full on"
    on, off, idle_on, idle_off = _words(input_registers(0.5))
    assert (on, off) == (0, int(0xFFFF * 0.5) >> 4) and (idle_on, idle_off) == (0, 0x1000)
    on, off, neg_on, neg_off = _words(input_registers(-0.25))
    assert (on, off) == (0, 0x1000) and (neg_on, neg_off) == (0, int(0xFFFF * 0.25) >> 4)
    assert _words(input_registers(1.0))[:2] == (0x1000, 0), "full throttle: IN+ full on"


@pytest.mark.parametrize(
    ("old", "new", "want"),
    [
        (None, bytes(8), [(0, 8)]),  # unknown: everything
        (bytes(8), bytes(8), []),
        (bytes(8), bytes([0, 0, 1, 1, 0, 0, 0, 0]), [(2, 4)]),  # one OFF word
        # MERGE_GAP_BYTES equal bytes between two changes are rewritten, one more splits.
        (
            bytes(8),
            bytes([1] + [0] * MERGE_GAP_BYTES + [1] + [0] * (6 - MERGE_GAP_BYTES)),
            [(0, MERGE_GAP_BYTES + 2)],
        ),
        (
            bytes(8),
            bytes([1] + [0] * (MERGE_GAP_BYTES + 1) + [1] + [0] * (5 - MERGE_GAP_BYTES)),
            [(0, 1), (MERGE_GAP_BYTES + 2, MERGE_GAP_BYTES + 3)],
        ),
        (bytes(8), bytes([0, 0, 0, 0, 0, 0, 0, 9]), [(7, 8)]),
    ],
)
def test_changed_runs(old: bytes | None, new: bytes, want: list[tuple[int, int]]) -> None:
    got = changed_runs(old, new)
    assert got == want, f"want {want}, got {got}"


def _runs_by_definition(old: bytes, new: bytes) -> list[tuple[int, int]]:
    """Differing bytes, joined when at most MERGE_GAP_BYTES equal bytes lie between."""
    runs: list[list[int]] = []
    for i in (i for i in range(len(new)) if old[i] != new[i]):
        if runs and i - runs[-1][1] <= MERGE_GAP_BYTES:
            runs[-1][1] = i + 1
        else:
            runs.append([i, i + 1])
    return [(a, b) for a, b in runs]


@given(st.binary(min_size=8, max_size=8), st.binary(min_size=8, max_size=8))
def test_changed_runs_match_their_definition(old: bytes, new: bytes) -> None:
    assert changed_runs(old, new) == _runs_by_definition(old, new)
