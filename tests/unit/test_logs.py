"""Telemetry CSV, event log, run directories and reading the CSV back (zodiaq_fw.logs)."""

from __future__ import annotations

import errno
import json
import math
import os
import signal
import subprocess
import sys
import time
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from zodiaq_fw.logs import (
    TELEMETRY_COLUMNS,
    TRUTH_COLUMNS,
    EventLog,
    TelemetryLog,
    log_parts,
    prune_old_runs,
    read_telemetry,
    run_log_dir,
)

_WIDTH = len(TELEMETRY_COLUMNS)
_HEADER = ",".join(TELEMETRY_COLUMNS) + "\n"


def _disk_lines(path: Path) -> list[str]:
    """What another process would see now (not what is still in our buffer)."""
    return path.read_text(encoding="utf-8").splitlines()


def _cells(path: Path, line: int) -> dict[str, str]:
    lines = _disk_lines(path)
    return dict(zip(lines[0].split(","), lines[line].split(","), strict=True))


def test_columns_are_the_documented_52() -> None:
    assert len(TELEMETRY_COLUMNS) == 52, f"want 52 columns, got {len(TELEMETRY_COLUMNS)}"
    assert TELEMETRY_COLUMNS[10] == "thr_1" and TELEMETRY_COLUMNS[21] == "thr_12"
    assert TELEMETRY_COLUMNS[22:26] == ("temp_c", "rh_pct", "failsafes", "fs_action")
    assert TELEMETRY_COLUMNS[26] == "health_ms5837" and TELEMETRY_COLUMNS[32] == "health_modem"
    assert TELEMETRY_COLUMNS[33:36] == ("driven_mask", "tick_late_ms", "failed_mask")
    assert TELEMETRY_COLUMNS[36] == "wrench_tz_nm" and TELEMETRY_COLUMNS[40] == "unalloc_tz_nm"
    assert TELEMETRY_COLUMNS[44:47] == ("scale_depth", "scale_heading", "scale_planar")
    assert TELEMETRY_COLUMNS[47] == "camera_recording"
    assert TELEMETRY_COLUMNS[48:] == (
        "monitor_res_fz_n",
        "monitor_res_tz_nm",
        "monitor_probe",
        "monitor_suspect",
    )


def test_header_is_written_and_on_disk_at_once(tmp_path: Path) -> None:
    path = tmp_path / "deep" / "run" / "telemetry.csv"
    log = TelemetryLog(path, extra_columns=TRUTH_COLUMNS)
    try:
        want = ",".join(TELEMETRY_COLUMNS + TRUTH_COLUMNS)
        got = _disk_lines(path)
        assert got == [want], f"want header only {want!r}, got {got!r}"
        assert log.path == path
        assert log.rows_written == 0
    finally:
        log.close()


def test_row_formatting(tmp_path: Path) -> None:
    path = tmp_path / "t.csv"
    with TelemetryLog(path, extra_columns=("note",)) as log:
        log.write(
            12.3456,
            {
                "mode": "HOLD",
                "depth_m": 1.23456789,
                "heading_deg": 359.987654,
                "thr_3": -0.8,
                "thr_4": 0,
                "accel_x_mps2": 1.5e-7,
                "temp_c": np.float32(21.5),
                "note": "a, b",
            },
        )
        assert log.rows_written == 1
    # thr_5..thr_12 empty, then rh_pct and the 28 failsafe, health, driven, late, allocation,
    # camera and monitor columns empty.
    want = "12.346,HOLD,1.23457,,359.988,,,,1.5e-07,,,,-0.8,0" + "," * 9 + "21.5" + "," * 30
    want += '"a, b"'
    got = _disk_lines(path)[1]
    assert got == want, f"want {want!r}, got {got!r}"


def test_missing_none_and_nan_give_empty_cells(tmp_path: Path) -> None:
    path = tmp_path / "t.csv"
    with TelemetryLog(path) as log:
        log.write(1.0, {"depth_m": None, "heading_deg": math.nan, "roll_deg": 2.0})
    cells = _cells(path, 1)
    assert cells["depth_m"] == "" and cells["heading_deg"] == "", f"got {cells}"
    assert cells["pitch_deg"] == "" and cells["mode"] == "", f"got {cells}"
    assert cells["roll_deg"] == "2" and cells["t_s"] == "1.000", f"got {cells}"


def _mixed_rows() -> list[dict[str, Any]]:
    """Rows of changing shapes and types, as a run's ticks and its oddities give them."""
    rows: list[dict[str, Any]] = []
    for k in range(40):
        row: dict[str, Any] = {
            "t_s": 0.05 * k if k % 7 else None,
            "mode": ("IDLE", "HOLD", "a, b", 'say "x"')[k % 4],
            "depth_m": (None, 1.0 / (k + 1), math.nan, np.float64(k), math.inf)[k % 5],
            "thr_1": (0, -0.8, True, np.int64(3), np.float32(0.25))[k % 5],
            "failsafes": k,
        }
        if k % 3:
            row["heading_deg"] = 359.987654 * k
        rows.append(row)
    return rows


def test_rows_of_a_known_shape_are_formatted_as_cell_by_cell(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The per-shape %-format (every tick) writes exactly what the general path writes."""
    fast, slow = tmp_path / "fast.csv", tmp_path / "slow.csv"
    with TelemetryLog(fast) as log:
        for k, row in enumerate(_mixed_rows()):
            log.write(100.0 + k, row)
        made = [t for t in log._templates.values() if t]
        assert len(made) >= 5, f"the fast path made only {len(made)} formats"
    monkeypatch.setattr("zodiaq_fw.logs._MAX_TEMPLATES", 0)  # no template: every row by cells
    with TelemetryLog(slow) as log:
        for k, row in enumerate(_mixed_rows()):
            log.write(100.0 + k, row)
    got, want = _disk_lines(fast), _disk_lines(slow)
    assert len(want) == 41 and '"a, b"' in want[3] and ",inf," in want[5], f"got {want[:6]}"
    assert got == want, f"first difference: {next(p for p in zip(got, want) if p[0] != p[1])}"


def test_rows_given_as_values_are_written_as_the_same_rows_given_as_mappings(
    tmp_path: Path,
) -> None:
    """write_values (the control tick's path: every column's value in order) writes what write()
    writes, formats of its own and the cell-by-cell fallback (NaN, quoting) included."""
    by_values, by_rows = tmp_path / "values.csv", tmp_path / "rows.csv"
    with TelemetryLog(by_values) as log:
        index = {name: i for i, name in enumerate(log.columns)}
        for k, row in enumerate(_mixed_rows()):
            values: list[Any] = [None] * len(log.columns)
            for name, value in row.items():
                values[index[name]] = value
            got_row = log.write_values(100.0 + k, values)
            assert dict(got_row) == dict(zip(log.columns, values)), f"row {k} as a mapping"
        made = [t for t in log._value_templates.values() if t]
        assert len(made) >= 5, f"the fast path made only {len(made)} formats"
        with pytest.raises(ValueError, match="values for"):
            log.write_values(200.0, [1.0])
        assert log.rows_written == 40, "a rejected row is not counted"
    with TelemetryLog(by_rows) as log:
        for k, row in enumerate(_mixed_rows()):
            log.write(100.0 + k, row)
    got, want = _disk_lines(by_values), _disk_lines(by_rows)
    assert len(want) == 41 and '"a, b"' in want[3], f"got {want[:6]}"
    assert got == want, f"first difference: {next(p for p in zip(got, want) if p[0] != p[1])}"


def test_handed_off_rows_reach_the_disk_where_they_are_written(tmp_path: Path) -> None:
    """With a hand_off, a due flush gives its rows away; append_rows writes and syncs them."""
    path = tmp_path / "t.csv"
    handed: list[bytes] = []
    log = TelemetryLog(path, flush_s=1.0, hand_off=handed.append)
    for now_s in (0.0, 0.5, 1.0, 1.5):
        log.write(now_s, {"depth_m": now_s})
    assert len(handed) == 2 and len(_disk_lines(path)) == 1, "handed off, nothing written"
    for rows in handed:
        log.append_rows(rows)
    assert [line.split(",")[2] for line in _disk_lines(path)[1:]] == ["0", "0.5", "1"]
    log.close()  # the row of 1.5 s, still held: written by close itself
    assert len(_disk_lines(path)) == 5, f"got {_disk_lines(path)}"
    with pytest.raises(OSError, match="closed"):
        log.append_rows(handed[0])


def test_t_s_in_the_row_overrides_now_s(tmp_path: Path) -> None:
    path = tmp_path / "t.csv"
    with TelemetryLog(path) as log:
        log.write(100.0, {"t_s": 0.0504, "mode": "HOLD"})
    assert _disk_lines(path)[1].startswith("0.050,HOLD,"), f"got {_disk_lines(path)[1]!r}"


@pytest.mark.parametrize("key", ["depth_cm", "T_S", "true_x_m"])
def test_unknown_key_is_a_value_error_and_writes_nothing(tmp_path: Path, key: str) -> None:
    path = tmp_path / "t.csv"
    with TelemetryLog(path) as log:
        with pytest.raises(ValueError, match=key):
            log.write(0.0, {"depth_m": 1.0, key: 2.0})
        assert log.rows_written == 0
    assert len(_disk_lines(path)) == 1, "a rejected row must not reach the file"


def test_repeated_extra_column_is_rejected(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="depth_m"):
        TelemetryLog(tmp_path / "t.csv", extra_columns=("depth_m",))


def test_flush_follows_the_callers_clock(tmp_path: Path) -> None:
    path = tmp_path / "t.csv"
    log = TelemetryLog(path, flush_s=1.0)
    try:
        log.write(100.0, {"depth_m": 0.1})  # first row flushes: a live log is visibly alive
        assert len(_disk_lines(path)) == 2, f"want header + 1 row, got {_disk_lines(path)}"
        log.write(100.5, {"depth_m": 0.2})
        log.write(100.999, {"depth_m": 0.3})
        assert len(_disk_lines(path)) == 2, "rows before flush_s elapsed must stay buffered"
        log.write(101.0, {"depth_m": 0.4})
        assert len(_disk_lines(path)) == 5, f"want 4 rows at +1.0 s, got {_disk_lines(path)}"
        log.write(101.9, {"depth_m": 0.5})
        assert len(_disk_lines(path)) == 5, "the interval restarts at the last flush"
        log.flush()
        assert len(_disk_lines(path)) == 6, "flush() must hand the row to the OS"
    finally:
        log.close()


def test_close_flushes_and_is_idempotent(tmp_path: Path) -> None:
    path = tmp_path / "t.csv"
    log = TelemetryLog(path, flush_s=60.0)
    for k in range(20):
        log.write(k * 0.05, {"depth_m": k / 10})
    assert len(_disk_lines(path)) == 2, "only the first row is flushed before close"
    log.close()
    log.close()
    lines = _disk_lines(path)
    assert len(lines) == 21, f"want 20 rows after close, got {len(lines) - 1}"
    assert lines[-1].startswith("0.950,,1.9,"), f"got {lines[-1]!r}"
    with pytest.raises(ValueError, match="closed"):
        log.write(2.0, {})


def test_context_manager_closes_on_error(tmp_path: Path) -> None:
    path = tmp_path / "t.csv"
    with pytest.raises(RuntimeError), TelemetryLog(path, flush_s=60.0) as log:
        log.write(0.0, {})
        log.write(0.1, {"depth_m": 3.0})
        raise RuntimeError("tick crashed")
    assert _disk_lines(path)[-1].startswith("0.100,,3,"), "rows must survive an exception"


def test_event_log_json_lines_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "events.jsonl"
    events = EventLog(path)
    try:
        events.event(1.23456, "mode", "IDLE -> HOLD", old="IDLE", new="HOLD")
        # Readable before close: events are flushed one by one.
        first = json.loads(_disk_lines(path)[0])
        assert first == {
            "t_s": 1.235,
            "level": "info",
            "kind": "mode",
            "msg": "IDLE -> HOLD",
            "old": "IDLE",
            "new": "HOLD",
        }, f"got {first}"
        events.event(
            2.0,
            "failsafe",
            "depth limit",
            level="error",
            depth_m=np.float64(2.6),
            limit_m=np.float32(2.5),
            motors=[1, 2],
            rate=math.inf,
        )
    finally:
        events.close()
    second = json.loads(_disk_lines(path)[1])
    assert second["level"] == "error" and second["kind"] == "failsafe", f"got {second}"
    assert second["depth_m"] == 2.6 and second["limit_m"] == 2.5, f"got {second}"
    assert second["motors"] == [1, 2] and second["rate"] == "inf", f"got {second}"


def test_event_log_rejects_bad_level_and_reserved_key(tmp_path: Path) -> None:
    with EventLog(tmp_path / "e.jsonl") as events:
        with pytest.raises(ValueError, match="level"):
            events.event(0.0, "fault", "x", level="critical")
        with pytest.raises(ValueError, match="t_s"):
            events.event(0.0, "fault", "x", t_s=5.0)
    assert (tmp_path / "e.jsonl").read_text(encoding="utf-8") == ""


def test_read_telemetry_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "t.csv"
    written = [
        (0.0, {"mode": "IDLE", "depth_m": 0.012, "thr_1": 0.0, "true_x_m": -1.5}),
        (0.05, {"mode": "HOLD", "depth_m": 0.5, "depth_sp_m": 0.5, "thr_1": -0.8, "thr_12": 0.8}),
        (0.1, {"mode": "HOLD", "depth_m": 0.49, "heading_deg": 359.5, "true_x_m": 2.25}),
    ]
    with TelemetryLog(path, extra_columns=TRUTH_COLUMNS) as log:
        for now_s, row in written:
            log.write(now_s, row)
    got = read_telemetry(path)
    assert list(got) == [*TELEMETRY_COLUMNS, *TRUTH_COLUMNS]
    assert got["mode"] == ["IDLE", "HOLD", "HOLD"]
    np.testing.assert_array_equal(got["t_s"], [0.0, 0.05, 0.1])
    np.testing.assert_array_equal(got["depth_m"], [0.012, 0.5, 0.49])
    np.testing.assert_array_equal(got["depth_sp_m"], [np.nan, 0.5, np.nan])
    np.testing.assert_array_equal(got["thr_1"], [0.0, -0.8, np.nan])
    np.testing.assert_array_equal(got["thr_12"], [np.nan, 0.8, np.nan])
    np.testing.assert_array_equal(got["heading_deg"], [np.nan, np.nan, 359.5])
    np.testing.assert_array_equal(got["true_x_m"], [-1.5, np.nan, 2.25])
    assert got["rh_pct"].shape == (3,) and np.isnan(got["rh_pct"]).all()


def test_read_telemetry_header_only_gives_empty_columns(tmp_path: Path) -> None:
    path = tmp_path / "t.csv"
    TelemetryLog(path).close()
    got = read_telemetry(path)
    assert got["mode"] == [] and got["depth_m"].shape == (0,), f"got {got['depth_m']!r}"


@pytest.mark.parametrize("cut_chars", [-1, 7], ids=["only-its-newline", "mid-row"])
def test_read_telemetry_drops_a_truncated_last_row(tmp_path: Path, cut_chars: int) -> None:
    path = tmp_path / "t.csv"
    with TelemetryLog(path, extra_columns=("note",)) as log:
        log.write(0.0, {"depth_m": 1.0, "note": "1234"})
        log.write(0.05, {"depth_m": 1.1, "note": "5678"})
    text = path.read_text(encoding="utf-8")
    last_row = text.rindex("\n", 0, -1) + 1
    # Killed mid-write: even a row with all its cells ("56" of "5678") is incomplete.
    cut = text[:cut_chars] if cut_chars < 0 else text[: last_row + cut_chars]
    path.write_text(cut, encoding="utf-8")
    got = read_telemetry(path)
    np.testing.assert_array_equal(got["depth_m"], [1.0])
    np.testing.assert_array_equal(got["note"], [1234.0])


@pytest.mark.parametrize(
    ("content", "match"),
    [
        ("", "empty"),
        ("time,depth\n0,1\n", "header lacks t_s, mode, depth_m"),
        (_HEADER + "0,HOLD,x" + "," * (_WIDTH - 3) + "\n", "line 2.*depth_m"),
        (_HEADER + "0,HOLD\n" + "0" + "," * (_WIDTH - 1) + "\n", "line 2 has 2 cells"),
        (_HEADER + "0" + "," * (_WIDTH - 1) + "\n0,HOLD\n", "line 3 has 2 cells"),
    ],
)
def test_read_telemetry_rejects_malformed_files(tmp_path: Path, content: str, match: str) -> None:
    path = tmp_path / "bad.csv"
    path.write_text(content, encoding="utf-8")
    with pytest.raises(ValueError, match=match):
        read_telemetry(path)


def test_run_log_dir_is_unique(tmp_path: Path) -> None:
    now = datetime(2025, 1, 2, 3, 4, 5)
    got = [run_log_dir(tmp_path / "logs", now) for _ in range(3)]
    names = ("20250102-030405", "20250102-030405-2", "20250102-030405-3")
    want = [tmp_path / "logs" / name for name in names]
    assert got == want, f"want {want}, got {got}"
    assert all(path.is_dir() for path in got)
    later = run_log_dir(tmp_path / "logs", datetime(2025, 1, 2, 3, 4, 6))
    assert later.name == "20250102-030406", f"got {later.name}"


def test_sync_runs_after_each_flush_on_the_files_descriptor(tmp_path: Path) -> None:
    path = tmp_path / "t.csv"
    synced: list[tuple[int, int]] = []  # (inode of the fd, lines on disk) at each sync

    def sync(fd: int) -> None:
        synced.append((os.fstat(fd).st_ino, len(_disk_lines(path))))

    log = TelemetryLog(path, flush_s=1.0, sync=sync)
    inode = path.stat().st_ino
    for now_s in (0.0, 0.5, 1.0, 1.5, 2.0, 2.5):
        log.write(now_s, {"depth_m": now_s})
    want = [(inode, 2), (inode, 4), (inode, 6)]  # at 0.0, 1.0 and 2.0 s, rows already written
    assert synced == want, f"want {want}, got {synced}"
    log.close()  # the row of 2.5 s: flushed and synced through the hook, then fsynced inline
    assert synced[3:] == [(inode, 7)], f"got {synced}"

    events_synced: list[int] = []
    with EventLog(tmp_path / "e.jsonl", sync=events_synced.append) as events:
        for k in range(3):
            events.event(k, "mode", f"event {k}")
            assert len(events_synced) == k + 1, f"event {k} not synced: {events_synced}"


def test_rows_reach_the_disk_only_at_flushes(tmp_path: Path) -> None:
    path = tmp_path / "t.csv"
    with TelemetryLog(path, extra_columns=("note",), flush_s=60.0) as log:
        log.write(0.0, {"note": "first"})
        flushed = path.read_bytes()
        # 200 kB of rows: a 64 KiB io buffer would pass some on by itself, whole rows or not.
        for k in range(1, 101):
            log.write(k * 0.05, {"depth_m": k, "note": "n" * 2000})
            on_disk = path.read_bytes()
            assert on_disk == flushed, f"row {k}: {len(on_disk) - len(flushed)} B reached disk"
        log.flush()
        assert path.read_bytes().endswith(b"n" * 2000 + b"\n")
    np.testing.assert_array_equal(read_telemetry(path)["depth_m"][1:], np.arange(1, 101))


# A child process writes telemetry and events at fake clock times until it is SIGKILLed; run
# in-process with a row count it gives the reference: what the files would hold had it not died.
_WRITER = """
from pathlib import Path
from zodiaq_fw.logs import EventLog, TelemetryLog

def run(run_dir: Path, rows: int | None) -> None:
    telemetry = TelemetryLog(
        run_dir / "telemetry.csv", extra_columns=("note",), flush_s=0.25, max_file_bytes=8000
    )
    events = EventLog(run_dir / "events.jsonl", max_file_bytes=400)
    k = 0
    while rows is None or k < rows:
        now_s = k * 0.05
        row = {"mode": "HOLD", "depth_m": k / 1000, "thr_1": (k % 17) / 17, "note": "x" * (k % 50)}
        telemetry.write(now_s, row)
        if k % 10 == 0:
            events.event(now_s, "tick", f"row {k}", row=k)
        k += 1
    telemetry.close()
    events.close()
"""


def _assert_prefix_of(got: list[Path], want: list[Path]) -> None:
    """got's parts are want's, the last one possibly cut short."""
    assert 0 < len(got) <= len(want), f"want up to {len(want)} parts, got {got}"
    for index, (part, ref) in enumerate(zip(got, want)):
        data, ref_data = part.read_bytes(), ref.read_bytes()
        if index < len(got) - 1:
            assert data == ref_data, f"{part.name} differs from an uninterrupted run"
        else:
            assert ref_data.startswith(data), f"{part.name} is not a prefix of its reference"


def test_sigkill_leaves_every_complete_line_parseable(tmp_path: Path) -> None:
    killed, reference = tmp_path / "killed", tmp_path / "reference"
    killed.mkdir()
    code = _WRITER + "\nimport sys\nrun(Path(sys.argv[1]), None)\n"
    child = subprocess.Popen(
        [sys.executable, "-c", code, str(killed)],
        cwd=Path(__file__).resolve().parents[2],
        stderr=subprocess.PIPE,
    )
    try:
        deadline = time.monotonic() + 30.0
        while len(log_parts(killed / "telemetry.csv")) < 3:  # kill while it is writing
            assert child.poll() is None, f"writer died: {child.communicate()[1].decode()}"
            assert time.monotonic() < deadline, "writer wrote too little in 30 s"
            time.sleep(0.001)
        os.kill(child.pid, signal.SIGKILL)
    finally:
        child.kill()
        child.communicate()
    assert child.returncode == -signal.SIGKILL, f"got exit code {child.returncode}"

    parts = log_parts(killed / "telemetry.csv")
    tables = [read_telemetry(part) for part in parts]
    depth_m = np.concatenate([table["depth_m"] for table in tables])
    np.testing.assert_allclose(depth_m, np.arange(depth_m.size) / 1000, rtol=1e-6)
    event_parts = log_parts(killed / "events.jsonl")
    lines = [line for part in event_parts for line in _disk_lines(part)]
    rows = [json.loads(line)["row"] for line in lines]
    assert rows == list(range(0, 10 * len(rows), 10)), f"got event rows {rows}"

    reference.mkdir()
    namespace: dict[str, Any] = {}
    exec(_WRITER, namespace)
    namespace["run"](reference, depth_m.size + 200)
    _assert_prefix_of(parts, log_parts(reference / "telemetry.csv"))
    _assert_prefix_of(event_parts, log_parts(reference / "events.jsonl"))


def test_rotation_by_size_gives_parts_that_each_parse(tmp_path: Path) -> None:
    path = tmp_path / "run" / "telemetry.csv"
    header_bytes = len(_HEADER)
    max_bytes = header_bytes + 125  # two rows of about 57 B
    rotated: list[Path] = []
    with TelemetryLog(path, flush_s=1.0, max_file_bytes=max_bytes, on_rotate=rotated.append) as log:
        for k in range(9):
            log.write(float(k), {"depth_m": k})  # one flush per row
    parts = log_parts(path)
    names = [part.name for part in parts]
    want = ["telemetry.csv", *(f"telemetry-{i:03d}.csv" for i in range(1, 5))]
    assert names == want, f"want {want}, got {names}"
    assert rotated == parts[1:], f"on_rotate got {rotated}"
    sizes = [part.stat().st_size for part in parts]
    assert max(sizes) <= max_bytes, f"parts of {sizes} B, limit {max_bytes} B"
    depth_m = [list(read_telemetry(part)["depth_m"]) for part in parts]
    assert depth_m == [[0, 1], [2, 3], [4, 5], [6, 7], [8]], f"got {depth_m}"

    # A flush larger than the limit still goes somewhere: alone in a part of its own.
    with TelemetryLog(path, extra_columns=("note",), max_file_bytes=max_bytes) as log:
        log.write(0.0, {"depth_m": 0})
        log.write(1.0, {"depth_m": 1, "note": "n" * 200})
        log.write(2.0, {"depth_m": 2})
    depth_m = [list(read_telemetry(part)["depth_m"]) for part in log_parts(path)]
    assert depth_m == [[0], [1], [2]], f"got {depth_m} (stale parts must be gone too)"
    with pytest.raises(ValueError, match="max_file_bytes"):
        TelemetryLog(path, max_file_bytes=header_bytes)


def test_event_log_rotates_by_size(tmp_path: Path) -> None:
    path = tmp_path / "events.jsonl"
    rotated: list[Path] = []
    with EventLog(path, max_file_bytes=200, on_rotate=rotated.append) as events:
        for k in range(10):
            events.event(k, "tick", "x" * 20, row=k)  # 87 B a line: two per part
    parts = log_parts(path)
    assert [part.name for part in parts] == ["events.jsonl"] + [
        f"events-{i:03d}.jsonl" for i in range(1, 5)
    ], f"got {parts}"
    assert rotated == parts[1:], f"on_rotate got {rotated}"
    rows = [[json.loads(line)["row"] for line in _disk_lines(part)] for part in parts]
    assert rows == [[0, 1], [2, 3], [4, 5], [6, 7], [8, 9]], f"got {rows}"


def test_log_parts_are_in_numeric_order_and_skip_strangers(tmp_path: Path) -> None:
    for name in ("telemetry.csv", "telemetry-002.csv", "telemetry-1000.csv", "telemetry-999.csv"):
        (tmp_path / name).write_text("")
    for name in ("telemetry-01.csv", "telemetry-003.csv.bak", "events-001.jsonl", "telemetry.png"):
        (tmp_path / name).write_text("")
    got = [part.name for part in log_parts(tmp_path / "telemetry.csv")]
    want = ["telemetry.csv", "telemetry-002.csv", "telemetry-999.csv", "telemetry-1000.csv"]
    assert got == want, f"want {want}, got {got}"
    assert log_parts(tmp_path / "missing" / "telemetry.csv") == []


def _full_disk_after(monkeypatch: pytest.MonkeyPatch, kept_bytes: int) -> None:
    """The next os.write writes only kept_bytes, the one after it finds the disk full."""
    real_write = os.write
    calls = 0

    def write(fd: int, data: bytes) -> int:
        nonlocal calls
        calls += 1
        if calls == 1:
            return real_write(fd, bytes(data)[:kept_bytes])
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "write", write)


@pytest.mark.parametrize("truncate_fails", [False, True], ids=["cut-back", "cut-back-later"])
def test_a_full_disk_mid_row_leaves_no_half_row(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, truncate_fails: bool
) -> None:
    path = tmp_path / "t.csv"
    with TelemetryLog(path, flush_s=1.0) as log:
        log.write(0.0, {"depth_m": 0})
        log.write(0.5, {"depth_m": 1})
        before = path.read_bytes()
        with monkeypatch.context() as patch:
            _full_disk_after(patch, kept_bytes=20)  # into the first of two rows
            if truncate_fails:
                patch.setattr(os, "ftruncate", _raise_eio)
            with pytest.raises(OSError) as raised:
                log.write(1.0, {"depth_m": 2})  # the flush of rows 1 and 2 fails mid-row
        assert raised.value.errno == errno.ENOSPC, f"got {raised.value!r}"
        on_disk = path.read_bytes()
        if truncate_fails:
            assert len(on_disk) > len(before), "the fake should have left a torn row"
        else:
            assert on_disk == before, "a failed write must be cut back to the last row end"
        log.write(1.5, {"depth_m": 3})  # buffered: the next flush is due at 2.0 s
        log.write(2.0, {"depth_m": 4})
    got = read_telemetry(path)["depth_m"]  # raises on a torn row in the middle
    np.testing.assert_array_equal(got, [0, 3, 4])  # rows 1 and 2 went with the failed flush


def _raise_eio(fd: int, length: int) -> None:
    raise OSError(errno.EIO, "Input/output error")


def test_a_full_disk_fails_one_event_only(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "e.jsonl"
    with EventLog(path) as events:
        events.event(0.0, "mode", "first")
        with monkeypatch.context() as patch:
            _full_disk_after(patch, kept_bytes=10)
            with pytest.raises(OSError, match="No space"):
                events.event(1.0, "mode", "lost")
        events.event(2.0, "mode", "third")
    got = [json.loads(line)["msg"] for line in _disk_lines(path)]
    assert got == ["first", "third"], f"got {got}"


def test_a_part_that_cannot_be_started_is_retried(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "t.csv"
    with TelemetryLog(path, max_file_bytes=len(_HEADER) + 60) as log:
        log.write(0.0, {"depth_m": 0})
        with monkeypatch.context() as patch:
            _full_disk_after(patch, kept_bytes=5)  # the new part's header is cut, then ENOSPC
            with pytest.raises(OSError, match="No space"):
                log.write(1.0, {"depth_m": 1})
        left = sorted(tmp_path.iterdir())
        assert left == [path], f"a part without its whole header must not be left, got {left}"
        log.write(2.0, {"depth_m": 2})
    depth_m = [list(read_telemetry(part)["depth_m"]) for part in log_parts(path)]
    assert depth_m == [[0], [2]], f"got {depth_m}"


def test_every_visible_part_parses_at_every_write(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "t.csv"
    seen: list[list[str]] = []  # parts a reader finds as each os.write starts
    real_write = os.write

    def write(fd: int, data: bytes) -> int:
        parts = log_parts(path)
        for part in parts:
            read_telemetry(part)  # raises for a part without its whole header
        seen.append([part.name for part in parts])
        return real_write(fd, data)

    monkeypatch.setattr(os, "write", write)
    with TelemetryLog(path, max_file_bytes=len(_HEADER) + 60) as log:
        log.write(0.0, {"depth_m": 0})
        log.write(1.0, {"depth_m": 1})  # rotates: the header of t-001.csv, then the row
    want = [[], ["t.csv"], ["t.csv"], ["t.csv", "t-001.csv"]]
    assert seen == want, f"want {want}, got {seen}"


def _make_runs(base: Path, names: list[str]) -> None:
    for name in names:
        (base / name).mkdir(parents=True)
        (base / name / "telemetry.csv").write_text("t_s\n")


def test_prune_old_runs_deletes_oldest_first_and_never_keep_nor_strangers(tmp_path: Path) -> None:
    base = tmp_path / "logs"
    runs = [
        "20250101-000000",
        "20250101-000000-2",
        "20250101-000000-10",  # after -2, although it sorts before it as text
        "20250102-120000",
        "20250103-000000",
    ]
    strangers = ["notes", "2025-01-01", "20250101-000000-x", "20250101-0000001"]
    _make_runs(base, runs + strangers)
    (base / "20240101-000000.tar").write_text("")
    outside = tmp_path / "elsewhere"
    _make_runs(outside, ["20240101-000000"])
    (base / "20240101-000000").symlink_to(outside / "20240101-000000")
    keep = base / "20250102-120000"
    seen_paths: list[Path] = []

    def disk_free(path: Path) -> int:  # each run holds 10 B; 50 B free with all of them
        seen_paths.append(path)
        return 100 - 10 * sum((base / name).is_dir() for name in runs)

    got = prune_old_runs(base, 80, keep=keep, disk_free=disk_free)
    assert got == [base / name for name in runs[:3]], f"got {got}"
    assert set(seen_paths) == {base}, f"disk_free asked about {seen_paths}"
    assert prune_old_runs(base, 80, keep=keep, disk_free=disk_free) == [], "floor already met"

    got = prune_old_runs(base, 1000, keep=keep, disk_free=disk_free)  # floor out of reach
    assert got == [base / "20250103-000000"], f"got {got}"
    left = sorted(path.name for path in base.iterdir())
    want = sorted([*strangers, "20240101-000000", "20240101-000000.tar", "20250102-120000"])
    assert left == want, f"want {want} left, got {left}"
    assert (outside / "20240101-000000" / "telemetry.csv").exists(), "a symlink's target"


def test_prune_old_runs_measures_the_real_disk_by_default(tmp_path: Path) -> None:
    _make_runs(tmp_path, ["20250101-000000"])
    assert prune_old_runs(tmp_path, 1) == [], "any disk has a byte free"
    assert prune_old_runs(tmp_path, 1 << 62) == [tmp_path / "20250101-000000"]


def test_a_log_from_before_the_camera_still_reads(tmp_path: Path) -> None:
    older = [c for c in TELEMETRY_COLUMNS if c != "camera_recording"]
    path = tmp_path / "old.csv"
    path.write_text(",".join(older) + "\n" + ",".join(["1.0", "HOLD"] + [""] * (len(older) - 2)))
    path.write_text(path.read_text() + "\n")
    log = read_telemetry(path)
    assert np.isnan(log["camera_recording"]).all() and len(log["camera_recording"]) == 1
