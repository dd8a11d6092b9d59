"""Run logs: the per-tick telemetry CSV, the JSON-lines event log, run directories, reading back.

Durability: telemetry rows collect in memory and reach the OS, whole rows only, every ``flush_s``
of the caller's clock, each time followed by a sync (os.fsync unless a hook is given); every event
is written and synced at once. A file on disk therefore always ends at a line end, except during
one os.write, so a killed process leaves every complete line parseable; a failed write (a full
disk) is cut back to the last line end before anything else is appended.

Rotation: a log is a sequence of parts. ``telemetry.csv`` is the first; when a write would take a
part past ``max_file_bytes`` it is fsynced and closed and the log continues in
``telemetry-001.csv``, ``telemetry-002.csv``, ... (``events.jsonl``, ``events-001.jsonl``, ...).
Every telemetry part starts with the header row, so each parses on its own; log_parts() lists
them in write order. prune_old_runs() keeps a free-disk floor by deleting the oldest runs.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import logging
import math
import numbers
import os
import re
import shutil
import weakref
from collections.abc import Callable, Iterator, Mapping, Sequence
from datetime import datetime
from pathlib import Path
from types import TracebackType
from typing import Any, Self

import numpy as np

logger = logging.getLogger(__name__)

TELEMETRY_COLUMNS: tuple[str, ...] = (
    "t_s",
    "mode",
    "depth_m",
    "depth_sp_m",
    "heading_deg",
    "heading_sp_deg",
    "roll_deg",
    "pitch_deg",
    "accel_x_mps2",
    "accel_y_mps2",
    *(f"thr_{i}" for i in range(1, 13)),
    "temp_c",
    "rh_pct",
    "failsafes",
    "fs_action",
    *(f"health_{part}" for part in ("ms5837", "bno055", "sht31", "hat0", "hat1", "hat2", "modem")),
    "driven_mask",
    "tick_late_ms",
    "failed_mask",
    "wrench_tz_nm",
    "wrench_fx_n",
    "wrench_fy_n",
    "wrench_fz_n",
    "unalloc_tz_nm",
    "unalloc_fx_n",
    "unalloc_fy_n",
    "unalloc_fz_n",
    "scale_depth",
    "scale_heading",
    "scale_planar",
    "camera_recording",
    "monitor_res_fz_n",
    "monitor_res_tz_nm",
    "monitor_probe",
    "monitor_suspect",
)
"""Columns every telemetry CSV starts with; thr_i = omega_i / omega_max of motor Mi (signed), as
commanded. failsafes: bitmask of latched failsafes (control/safety.py FailsafeKind bits);
fs_action: the strongest failsafe action in force (NONE, SURFACE, ...); health_<part>: 0 ok,
1 degraded (stale or recovering), 2 lost; driven_mask: bit i set when motor M(i+1)'s last write
reached its HAT and the HAT has passed its checks since it last failed one (what was really
driven: a stuck chip ACKs writes it does not take); tick_late_ms: how long after it was due the
tick started (a tick that cannot keep its rate shows here); failed_mask: bit i set when motor M(i+1)
is left out of the allocation (declared failed, or on a lost HAT); wrench_*: the wrench the
allocation achieves per its model, [tau_z (N m), Fx, Fy, Fz (N)] in the body frame about the CM;
unalloc_*: the demand it could not give (demand less achieved, same units); scale_*: the share
(0..1) of the depth, heading and planar demand granted; camera_recording: 1 while the camera
records; monitor_res_fz_n, monitor_res_tz_nm: the failed-motor monitor's last block residual
(world up force N, yaw torque N m: predicted less what the motion shows; control/motor_monitor.py),
monitor_probe: the motor it leaves out to test (0: none), monitor_suspect: its suspect (0: none)."""

TRUTH_COLUMNS: tuple[str, ...] = (
    "true_x_m",
    "true_y_m",
    "true_depth_m",
    "true_heading_deg",
    "true_roll_deg",
    "true_pitch_deg",
    "i2c_busy_ms",
)
"""Simulator ground truth (world frame ENU, see model.md section 1), appended as extra columns;
i2c_busy_ms: the simulated bus's wire time since the previous row."""

EVENT_LEVELS: tuple[str, ...] = ("info", "warning", "error")

_STRING_COLUMNS = frozenset({"mode", "fs_action"})
# Columns added after the first logs were written: a log without them still reads (all nan).
_LATER_COLUMNS = frozenset(
    {
        "camera_recording",
        "monitor_res_fz_n",
        "monitor_res_tz_nm",
        "monitor_probe",
        "monitor_suspect",
    }
)
DEFAULT_MAX_FILE_BYTES = 50 << 20
"""Size (B) past which a log continues in its next part: 50 MiB."""

Sync = Callable[[int], None]
"""Makes what was written to a file descriptor durable; os.fsync by default."""

# O_APPEND: after a failed write is cut back (ftruncate), the next write lands at the new end.
_OPEN_FLAGS = os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_APPEND | os.O_CLOEXEC
_RUN_DIR_NAME = re.compile(r"(\d{8}-\d{6})(?:-(\d+))?")  # as run_log_dir names them


def _needs_quotes(text: str) -> bool:
    """Whether text holds a character that csv.writer quotes, the delimiter aside: three
    substring tests (each a memchr) cost a row a fifth of what a regex search does."""
    return '"' in text or "\r" in text or "\n" in text


# A telemetry row's cell types and their %-format specs ("": an empty cell; unlisted types go
# cell by cell through _format_cell, as do rows of a shape past the cap on templates kept).
_CELL_SPECS: dict[type, str] = {
    float: ".6g",
    np.float64: ".6g",
    np.float32: ".6g",
    int: "d",
    bool: "d",
    np.int64: "d",
    str: "s",
    type(None): "",
}
_MAX_TEMPLATES = 64
_NO_TEMPLATE = ""


def _format_cell(value: float | str | None) -> str:
    """One CSV cell: empty for missing (None or NaN), 6 significant digits for reals."""
    # Exact types first (a row is mostly floats): the numbers ABCs below cost ~1 us a check.
    kind = type(value)
    if kind is float:
        return f"{value:.6g}" if value == value else ""  # NaN is not equal to itself
    if kind is str or kind is int:
        return str(value)
    if value is None:
        return ""
    if isinstance(value, str):
        return value
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):
        number = float(value)
        return "" if math.isnan(number) else format(number, ".6g")
    raise TypeError(f"telemetry value {value!r} is not a number, a string or None")


def _part_path(first: Path, index: int) -> Path:
    """Part `index` of the log whose first part is `first` (index 0 is `first` itself)."""
    return first if index == 0 else first.with_name(f"{first.stem}-{index:03d}{first.suffix}")


def log_parts(first: Path | str) -> list[Path]:
    """The existing parts of the log whose first part is `first` (e.g. run/telemetry.csv), in
    write order: `first`, then <stem>-001<suffix>, <stem>-002<suffix>, ..."""
    first = Path(first)
    pattern = re.compile(re.escape(first.stem) + r"-(\d{3,})" + re.escape(first.suffix))
    numbered: list[tuple[int, Path]] = []
    if first.parent.is_dir():
        for entry in first.parent.iterdir():
            match = pattern.fullmatch(entry.name)
            if match:
                numbered.append((int(match[1]), entry))
    return ([first] if first.exists() else []) + [path for _, path in sorted(numbered)]


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:  # os.write may write less than asked (a nearly full disk, a signal)
        view = view[os.write(fd, view) :]


def _close_fd(fd: int) -> None:
    """fsync inline, then close: a deferred sync hook could find the descriptor closed."""
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


class _PartedFile:
    """The open part of a log: append-only, whole lines, synced after every append, rotated by
    size. Opening starts the log afresh: the first part is truncated, stale numbered parts of an
    earlier log at the same path are removed."""

    def __init__(
        self,
        first: Path,
        header: bytes,
        max_bytes: int,
        sync: Sync | None,
        on_rotate: Callable[[Path], None] | None,
    ) -> None:
        if max_bytes <= len(header):
            raise ValueError(f"max_file_bytes must exceed the header ({len(header)} B)")
        self._first = first
        self._header = header
        self._max_bytes = max_bytes
        self._sync = os.fsync if sync is None else sync
        self._on_rotate = on_rotate
        first.parent.mkdir(parents=True, exist_ok=True)
        for stale in log_parts(first):
            if stale != first:
                stale.unlink()
        self._index = 0
        self._fd = self._open(first)
        self._size = len(header)  # bytes in the current part, always up to a line end
        self._torn = False  # a failed write left part of a line after _size

    @property
    def path(self) -> Path:
        """The part being written."""
        return _part_path(self._first, self._index)

    @property
    def closed(self) -> bool:
        return self._fd < 0

    def _open(self, path: Path) -> int:
        """Create path holding the header. It is written under a staging name and renamed, so a
        part without its whole header (which would not parse) never appears, not even when the
        process is killed in between; a failed write leaves no file."""
        staging = path.with_name(f".{path.name}.new")
        fd = os.open(staging, _OPEN_FLAGS, 0o666)
        try:
            _write_all(fd, self._header)
            os.replace(staging, path)
        except OSError:
            os.close(fd)
            staging.unlink(missing_ok=True)
            raise
        return fd

    def _rotate(self) -> None:
        """Continue in the next part; if it cannot be created, stay (retried at the next append)."""
        fd = self._open(_part_path(self._first, self._index + 1))
        old, self._fd = self._fd, fd
        self._index += 1
        self._size = len(self._header)
        _close_fd(old)
        if self._on_rotate is not None:
            self._on_rotate(self.path)

    def append(self, data: bytes) -> None:
        """Write whole lines at the end and sync them, first rotating when they would take the
        part past max_bytes (a part without lines takes them anyway). OSError propagates; the
        part then still ends at its last complete line, or is cut back to it before the next
        append."""
        if self._torn:
            os.ftruncate(self._fd, self._size)
            self._torn = False
        if self._size > len(self._header) and self._size + len(data) > self._max_bytes:
            self._rotate()
        try:
            _write_all(self._fd, data)
        except OSError:
            self._torn = True
            with contextlib.suppress(OSError):  # else the next append cuts it back
                os.ftruncate(self._fd, self._size)
                self._torn = False
            raise
        self._size += len(data)
        self._sync(self._fd)

    def close(self) -> None:
        """fsync inline and close. Idempotent."""
        if self._fd >= 0:
            fd, self._fd = self._fd, -1
            _close_fd(fd)


def _finish(file: _PartedFile, pending: list[bytes]) -> None:
    """Write the pending lines, fsync, close: close(), or a normal interpreter exit without it."""
    try:
        if pending and not file.closed:
            data = b"".join(pending)
            pending.clear()
            file.append(data)
    finally:
        file.close()


class _Log:
    """A log over a _PartedFile that close() (or a normal interpreter exit) finishes."""

    _path: Path
    _file: _PartedFile
    _finalizer: weakref.finalize

    def _adopt(self, file: _PartedFile, pending: list[bytes]) -> None:
        self._file = file
        self._finalizer = weakref.finalize(self, _finish, file, pending)

    @property
    def path(self) -> Path:
        """The first part (the log's name); log_parts(path) lists all of them."""
        return self._path

    def close(self) -> None:
        """Write what is pending, fsync, close. Idempotent."""
        self._finalizer()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


class TelemetryRow(Mapping[str, Any]):
    """A telemetry row as a read-only mapping over its values in column order."""

    __slots__ = ("_index", "_values")

    def __init__(self, index: Mapping[str, int], values: Sequence[Any]) -> None:
        self._index = index
        self._values = values

    def __getitem__(self, key: str) -> Any:
        return self._values[self._index[key]]

    def __iter__(self) -> Iterator[str]:
        return iter(self._index)

    def __len__(self) -> int:
        return len(self._index)


class TelemetryLog(_Log):
    """CSV with one row per control tick; header = TELEMETRY_COLUMNS + extra_columns, repeated at
    the top of every part.

    Rows are held in memory and written (whole rows, one os.write) then synced every flush_s (s)
    of the caller's clock, and on close. sync(fd) replaces os.fsync after each flush (rotation
    and close still fsync inline first). A part is rotated before a flush would take it past
    max_file_bytes (B); on_rotate(new_part) is called after each rotation (to prune old runs).

    hand_off(rows) takes a due flush's rows instead of writing them, to have them written by
    append_rows on another thread (the daemon's file thread: a control tick then never waits on
    the card). The hand-offs must be run in order, and close() only once the last has run.
    """

    def __init__(
        self,
        path: Path,
        extra_columns: Sequence[str] = (),
        flush_s: float = 1.0,
        *,
        max_file_bytes: int = DEFAULT_MAX_FILE_BYTES,
        sync: Sync | None = None,
        on_rotate: Callable[[Path], None] | None = None,
        hand_off: Callable[[bytes], None] | None = None,
    ) -> None:
        columns = (*TELEMETRY_COLUMNS, *extra_columns)
        duplicates = sorted({name for name in columns if columns.count(name) > 1})
        if duplicates:
            raise ValueError(f"telemetry columns repeated: {', '.join(duplicates)}")
        if not flush_s > 0.0:
            raise ValueError(f"flush_s must be > 0 s, got {flush_s!r}")
        self._path = Path(path)
        self._columns = columns
        self._index = {name: i for i, name in enumerate(columns)}
        self._flush_s = float(flush_s)
        self._next_flush_s: float | None = None
        self._rows_written = 0
        self._row_text = io.StringIO()
        self._writer = csv.writer(self._row_text, lineterminator="\n")
        self._empty_row = [""] * len(columns)
        self._templates: dict[tuple[tuple[str, ...], tuple[type, ...]], str] = {}
        self._value_templates: dict[tuple[type, ...], str] = {}  # write_values' per cell types
        self._pending: list[bytes] = []
        self._hand_off = hand_off
        header = self._csv_line(columns)
        self._adopt(_PartedFile(self._path, header, max_file_bytes, sync, on_rotate), self._pending)

    @property
    def columns(self) -> tuple[str, ...]:
        return self._columns

    @property
    def rows_written(self) -> int:
        """Rows accepted by write() (those lost to a failed flush included)."""
        return self._rows_written

    def _csv_line(self, cells: Sequence[str]) -> bytes:
        self._writer.writerow(cells)
        line = self._row_text.getvalue()
        self._row_text.seek(0)
        self._row_text.truncate()
        return line.encode("utf-8")

    def write(self, now_s: float, row: Mapping[str, float | str | None]) -> None:
        """Append one row at now_s (caller's clock, s, also the flush clock). Missing keys give
        empty cells; t_s is row["t_s"] when given, else now_s, written with ms resolution.

        Raises ValueError for a key that is not a column, OSError when the flush due now fails
        (its rows are dropped: memory stays bounded while a disk stays full; the next flush is
        tried flush_s later). With a hand_off, the flush and its OSError are append_rows'.
        """
        if self._file.closed:
            raise ValueError(f"telemetry log {self._path} is closed")
        line = self._fast_line(now_s, row)
        self._add(now_s, line if line is not None else self._csv_line(self._cells(now_s, row)))

    def write_values(self, now_s: float, values: Sequence[Any]) -> TelemetryRow:
        """Append one row given as the value of every column in column order (t_s first, the
        flush clock now_s); None is an empty cell, as in write(). The control tick's way: no
        mapping built, one %-format per sequence of cell types. Returns the row as a mapping.

        Raises ValueError for a wrong number of values, OSError as write() does.
        """
        if self._file.closed:
            raise ValueError(f"telemetry log {self._path} is closed")
        if len(values) != len(self._columns):
            raise ValueError(
                f"telemetry log {self._path}: {len(values)} values for {len(self._columns)} columns"
            )
        kinds = tuple(map(type, values))
        template = self._value_templates.get(kinds)
        if template is None:
            template = self._value_template(kinds)
        line = None
        if template is not _NO_TEMPLATE:
            text = template % tuple(values)
            # As in _fast_line: NaN, or a string cell csv.writer would quote: cell by cell.
            if "nan" not in text and text.count(",") == len(values) - 1 and not _needs_quotes(text):
                line = f"{text}\n".encode()
        row = TelemetryRow(self._index, values)
        if line is None:
            line = self._csv_line(self._cells(now_s, row))
        self._add(now_s, line)
        return row

    def _add(self, now_s: float, line: bytes) -> None:
        self._pending.append(line)
        self._rows_written += 1
        if self._next_flush_s is None or now_s >= self._next_flush_s:
            self._next_flush_s = now_s + self._flush_s
            self.flush()

    def _value_template(self, kinds: tuple[type, ...]) -> str:
        specs = [_CELL_SPECS.get(kind) for kind in kinds]
        if specs[0] in ("f", ".6g", "d"):
            specs[0] = ".3f"  # t_s, ms resolution
        if len(self._value_templates) >= _MAX_TEMPLATES or None in specs:
            template = _NO_TEMPLATE
        else:
            # "%.0s" prints nothing: a None value stays in the tuple and gives an empty cell.
            template = ",".join("%.0s" if spec == "" else f"%{spec}" for spec in specs)
        self._value_templates[kinds] = template
        return template

    def _fast_line(self, now_s: float, row: Mapping[str, Any]) -> bytes | None:
        """The row as one %-format of the mapping, the format made once per row shape (its keys
        and their value types: a tick's rows all have the same few); None where a cell needs
        _cells (NaN, a string csv.writer would quote, a type the shapes do not know)."""
        shape = (tuple(row), tuple(map(type, row.values())))
        template = self._templates.get(shape)
        if template is None:
            template = self._template(shape)
        if template is _NO_TEMPLATE:
            return None
        if "t_s" not in row:
            row = {**row, "t_s": now_s}
        text = template % row
        # "nan": a NaN cell (empty in the CSV); the comma count and quote check: a string cell
        # csv.writer would quote. Both rare: then the cell by cell path.
        if "nan" in text or text.count(",") != len(self._columns) - 1 or _needs_quotes(text):
            return None
        return f"{text}\n".encode()

    def _template(self, shape: tuple[tuple[str, ...], tuple[type, ...]]) -> str:
        keys, kinds = shape
        unknown = [name for name in keys if name not in self._index]
        if unknown:
            raise ValueError(
                f"telemetry log {self._path}: unknown column(s) {', '.join(map(repr, unknown))}"
            )
        specs = dict(zip(keys, map(_CELL_SPECS.get, kinds)))
        specs.setdefault("t_s", "f")
        if specs["t_s"] in ("f", ".6g", "d"):
            specs["t_s"] = ".3f"
        if len(self._templates) >= _MAX_TEMPLATES or None in specs.values():
            template = _NO_TEMPLATE
        else:
            cells = [
                "" if specs.get(name, "") == "" else f"%({name}){specs[name]}"
                for name in self._columns
            ]
            template = ",".join(cells)
        self._templates[shape] = template
        return template

    def _cells(self, now_s: float, row: Mapping[str, Any]) -> list[str]:
        """The row's cells one by one (the general path)."""
        index = self._index
        cells = self._empty_row.copy()
        for key, value in row.items():
            i = index.get(key)
            if i is None:
                unknown = [name for name in row if name not in index]
                raise ValueError(
                    f"telemetry log {self._path}: unknown column(s) {', '.join(map(repr, unknown))}"
                )
            cells[i] = _format_cell(value)
        t_s = row.get("t_s", now_s)
        cells[0] = "" if t_s is None else f"{float(t_s):.3f}"
        return cells

    def flush(self) -> None:
        """Write the held rows and sync them, or give them to hand_off; on OSError they are
        dropped and it propagates."""
        if self._file.closed or not self._pending:
            return
        data = b"".join(self._pending)
        self._pending.clear()
        if self._hand_off is None:
            self._file.append(data)
        else:
            self._hand_off(data)

    def append_rows(self, data: bytes) -> None:
        """Write and sync rows that flush() handed off; on OSError they are lost and it
        propagates (the part still ends at a whole row)."""
        if self._file.closed:
            raise OSError(f"telemetry log {self._path} is closed")
        self._file.append(data)


def _jsonable(value: Any) -> Any:
    """Event extras as strict JSON: numpy scalars to Python, non-finite floats and others to str."""
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, Mapping):
        return {str(key): _jsonable(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(item) for item in value]
    return str(value)


class EventLog(_Log):
    """JSON lines: {"t_s", "level", "kind", "msg", **extra}; each event is written and synced at
    once (sync as for TelemetryLog). Parts rotate by max_file_bytes (B) as for TelemetryLog."""

    def __init__(
        self,
        path: Path,
        *,
        max_file_bytes: int = DEFAULT_MAX_FILE_BYTES,
        sync: Sync | None = None,
        on_rotate: Callable[[Path], None] | None = None,
    ) -> None:
        self._path = Path(path)
        self._adopt(_PartedFile(self._path, b"", max_file_bytes, sync, on_rotate), [])

    def event(self, now_s: float, kind: str, msg: str, level: str = "info", **extra: Any) -> None:
        """Record one event at now_s (caller's clock, s); level is info, warning or error.

        Raises ValueError for a bad level or extra, OSError when the write or sync fails.
        """
        if level not in EVENT_LEVELS:
            raise ValueError(f"event level must be one of {EVENT_LEVELS}, got {level!r}")
        if "t_s" in extra:
            raise ValueError("event extra 't_s' is reserved: the time comes from now_s")
        if self._file.closed:
            raise ValueError(f"event log {self._path} is closed")
        record: dict[str, Any] = {
            "t_s": round(float(now_s), 3),
            "level": level,
            "kind": kind,
            "msg": msg,
        }
        record.update({key: _jsonable(value) for key, value in extra.items()})
        self._file.append((json.dumps(record, allow_nan=False) + "\n").encode("utf-8"))


def run_log_dir(base: Path, now_wall: datetime) -> Path:
    """Create and return base/YYYYmmdd-HHMMSS, or -2, -3, ... appended if that name is taken.

    mkdir without exist_ok is the uniqueness test, so two runs starting in the same second (or
    two processes) never share a directory.
    """
    base = Path(base)
    base.mkdir(parents=True, exist_ok=True)
    stem = now_wall.strftime("%Y%m%d-%H%M%S")
    suffix = 1
    while True:
        candidate = base / (stem if suffix == 1 else f"{stem}-{suffix}")
        try:
            candidate.mkdir()
        except FileExistsError:
            suffix += 1
            continue
        return candidate


def _free_bytes(path: Path) -> int:
    """Bytes available to this (unprivileged) process on path's filesystem."""
    return shutil.disk_usage(path).free


def prune_old_runs(
    base: Path,
    min_free_bytes: int,
    keep: Path | None = None,
    disk_free: Callable[[Path], int] = _free_bytes,
) -> list[Path]:
    """Delete the oldest run directories under base until disk_free(base) >= min_free_bytes (B).

    Only directories named as run_log_dir names them are candidates (nothing else in base is
    touched, symlinks neither), oldest first by name; `keep` (the current run) never is. Returns
    the deleted directories in deletion order; the floor stays unmet when no candidate is left.
    Raises OSError when base cannot be listed or a run cannot be deleted.
    """
    base = Path(base)
    kept = None if keep is None else Path(keep).resolve()
    runs: list[tuple[tuple[str, int], Path]] = []
    for entry in base.iterdir():
        match = _RUN_DIR_NAME.fullmatch(entry.name)
        if match and not entry.is_symlink() and entry.is_dir() and entry.resolve() != kept:
            runs.append(((match[1], int(match[2] or 1)), entry))
    deleted: list[Path] = []
    for _, run in sorted(runs):
        if disk_free(base) >= min_free_bytes:
            break
        shutil.rmtree(run)
        deleted.append(run)
    return deleted


def _numeric_column(name: str, cells: Sequence[str], first_line: int, path: Path) -> np.ndarray:
    """Cells as float64 (empty -> nan); ValueError naming the first bad cell."""
    try:
        return np.array([cell if cell else "nan" for cell in cells], dtype=np.float64)
    except ValueError:
        for offset, cell in enumerate(cells):
            try:
                float(cell or "nan")
            except ValueError:
                raise ValueError(
                    f"{path}: line {first_line + offset}, column {name!r}: {cell!r} is not a number"
                ) from None
        raise


def read_telemetry(path: Path | str) -> dict[str, np.ndarray | list[str]]:
    """Columns of a telemetry CSV by name: float arrays (empty cell -> nan), "mode" as list[str].

    Extra columns are float arrays when every cell parses, else lists of str. A last row without
    its newline (the writer was killed mid-write) is dropped with a warning. Raises OSError when the
    file cannot be read and ValueError when it is empty or not a telemetry CSV; messages name the
    file. One part of a rotated log is a telemetry CSV of its own (see log_parts).
    """
    path = Path(path)
    data = path.read_bytes()
    end = data.rfind(b"\n") + 1  # just past the last complete line
    try:
        text = data[:end].decode("utf-8")
    except UnicodeDecodeError as err:
        raise ValueError(f"{path}: not UTF-8 text ({err})") from err
    if 0 < end < len(data):
        logger.warning("%s: dropped a truncated last row (line %d)", path, text.count("\n") + 1)
    try:
        rows = list(csv.reader(io.StringIO(text, newline="")))
    except csv.Error as err:
        raise ValueError(f"{path}: not a CSV file ({err})") from err
    if not rows:
        raise ValueError(f"{path}: empty file (no complete header line)")
    header, body = rows[0], rows[1:]
    missing = [n for n in TELEMETRY_COLUMNS if n not in header and n not in _LATER_COLUMNS]
    if missing:
        shown = ", ".join(missing[:4]) + (", ..." if len(missing) > 4 else "")
        raise ValueError(f"{path}: not a telemetry CSV, header lacks {shown}")
    duplicates = sorted({name for name in header if header.count(name) > 1})
    if duplicates:
        raise ValueError(f"{path}: header repeats column(s) {', '.join(duplicates)}")
    width = len(header)
    for line_no, row in enumerate(body, start=2):
        if len(row) != width:
            raise ValueError(f"{path}: line {line_no} has {len(row)} cells, header has {width}")
    columns_cells = list(zip(*body)) if body else [() for _ in header]
    result: dict[str, np.ndarray | list[str]] = {}
    for name, cells in zip(header, columns_cells):
        if name in _STRING_COLUMNS:
            result[name] = list(cells)
        elif name in TELEMETRY_COLUMNS:
            result[name] = _numeric_column(name, cells, 2, path)
        else:
            try:
                result[name] = _numeric_column(name, cells, 2, path)
            except ValueError:
                result[name] = list(cells)
    for name in _LATER_COLUMNS - set(header):
        result[name] = np.full(len(body), np.nan)
    return result
