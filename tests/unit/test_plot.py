"""The telemetry plot (zodiaq_fw.tools.plot): figure files, heading unwrapping, CLI errors, and
one line (no traceback) when matplotlib, the `plot` extra, is not installed."""

from __future__ import annotations

import math
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from zodiaq_fw.logs import TELEMETRY_COLUMNS, TRUTH_COLUMNS, TelemetryLog
from zodiaq_fw.tools.plot import MATPLOTLIB_MISSING, heading_for_plot, plot_log, plot_main

_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _synthetic_log(path: Path, with_truth: bool, n_rows: int = 600) -> Path:
    """30 s at 20 Hz: IDLE, then HOLD at 0.5 m turning through north (350 -> 20 deg), DIRECT."""
    extra = TRUTH_COLUMNS if with_truth else ()
    with TelemetryLog(path, extra_columns=extra) as log:
        for k in range(n_rows):
            t_s = k * 0.05
            mode = "IDLE" if t_s < 5.0 else ("HOLD" if t_s < 25.0 else "DIRECT")
            heading_deg = (350.0 + 1.5 * t_s) % 360.0
            row: dict[str, float | str | None] = {
                "mode": mode,
                "depth_m": 0.5 * (1.0 - math.exp(-t_s / 4.0)),
                "depth_sp_m": None if mode == "IDLE" else 0.5,
                "heading_deg": heading_deg,
                "heading_sp_deg": None if mode == "IDLE" else 5.0,
                "roll_deg": 2.0 * math.sin(t_s),
                "pitch_deg": -1.0,
                **{f"thr_{i}": 0.8 * math.sin(0.3 * t_s + i) for i in range(1, 13)},
            }
            if with_truth:
                row |= {
                    "true_x_m": 0.04 * t_s,
                    "true_y_m": 0.1 * math.sin(0.2 * t_s),
                    "true_depth_m": row["depth_m"],
                    "true_heading_deg": heading_deg,
                }
            log.write(t_s, row)
    return path


def _png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == _PNG_MAGIC, f"want PNG magic {_PNG_MAGIC!r}, got {data[:8]!r}"
    assert data[12:16] == b"IHDR", f"want IHDR chunk first, got {data[12:16]!r}"
    width, height = struct.unpack(">II", data[16:24])
    return width, height


@pytest.fixture(scope="module")
def rendered(tmp_path_factory: pytest.TempPathFactory) -> dict[bool, Path]:
    """One figure per log flavour (rendering costs ~0.5 s, so the tests share them)."""
    base = tmp_path_factory.mktemp("plots")
    return {
        with_truth: plot_log(
            _synthetic_log(base / f"run-{with_truth}.csv", with_truth),
            base / "figs" / f"run-{with_truth}.png",
            title="synthetic",
        )
        for with_truth in (False, True)
    }


@pytest.mark.parametrize("with_truth", [False, True])
def test_plot_log_writes_a_12_by_9_inch_png(rendered: dict[bool, Path], with_truth: bool) -> None:
    out_png = rendered[with_truth]
    assert out_png.name == f"run-{with_truth}.png" and out_png.parent.name == "figs"
    assert _png_size(out_png) == (1200, 900), f"want 1200x900 px, got {_png_size(out_png)}"
    size_b = out_png.stat().st_size
    assert 30_000 < size_b < 2_000_000, f"want a plausible figure size, got {size_b} bytes"


def test_plot_with_truth_draws_more_than_without(rendered: dict[bool, Path]) -> None:
    plain_b, truth_b = (rendered[flag].stat().st_size for flag in (False, True))
    assert truth_b > plain_b, f"the path panel must add content: {truth_b} <= {plain_b} bytes"


def test_plot_of_a_header_only_log_is_a_value_error(tmp_path: Path) -> None:
    path = tmp_path / "empty.csv"
    TelemetryLog(path).close()
    with pytest.raises(ValueError, match="no telemetry rows"):
        plot_log(path, tmp_path / "x.png")


def test_heading_crossing_north_is_unwrapped_and_setpoint_follows() -> None:
    heading = np.array([350.0, 355.0, 0.0, 5.0, np.nan, 10.0])
    setpoint = np.array([np.nan, 0.0, 0.0, 0.0, 0.0, 359.0])
    got_heading, got_setpoint = heading_for_plot(heading, setpoint)
    np.testing.assert_allclose(got_heading, [350.0, 355.0, 360.0, 365.0, np.nan, 370.0])
    # The setpoint sits within 180 deg of the heading; where the heading is nan, so is it.
    np.testing.assert_allclose(got_setpoint, [np.nan, 360.0, 360.0, 360.0, np.nan, 359.0])


def test_heading_without_measurement_uses_the_setpoint_branch() -> None:
    heading = np.full(3, np.nan)
    got_heading, got_setpoint = heading_for_plot(heading, np.array([358.0, 2.0, 6.0]))
    np.testing.assert_allclose(got_setpoint, [358.0, 362.0, 366.0])
    assert np.isnan(got_heading).all()


def test_plot_main_default_output_is_beside_the_csv(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    csv_path = _synthetic_log(tmp_path / "run.csv", with_truth=False, n_rows=100)
    assert plot_main([str(csv_path)]) == 0
    assert _png_size(tmp_path / "run.png") == (1200, 900)
    assert capsys.readouterr().err == ""


def _one_error_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert len(lines) == 1, f"want one stderr line, got {lines!r}"
    assert "Traceback" not in err
    return lines[0]


def test_plot_main_missing_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    missing = tmp_path / "nope.csv"
    assert plot_main([str(missing), "-o", str(tmp_path / "x.png")]) == 2
    line = _one_error_line(capsys)
    assert line == f"zodiaq-fw plot: error: {missing}: No such file or directory", f"got {line!r}"
    assert not (tmp_path / "x.png").exists()


@pytest.mark.parametrize(
    ("content", "expect"),
    [
        ("time,depth\n0.0,1.0\n", "not a telemetry CSV, header lacks t_s, mode, depth_m"),
        ("", "empty file"),
        (",".join(TELEMETRY_COLUMNS) + "\n", "no telemetry rows"),
        (
            ",".join(TELEMETRY_COLUMNS)
            + "\n0,HOLD,deep"
            + "," * (len(TELEMETRY_COLUMNS) - 3)
            + "\n",
            "'deep' is not a number",
        ),
    ],
)
def test_plot_main_bad_csv(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], content: str, expect: str
) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text(content, encoding="utf-8")
    assert plot_main([str(bad), "--title", "t"]) == 2
    line = _one_error_line(capsys)
    assert line.startswith("zodiaq-fw plot: error: ") and expect in line, f"got {line!r}"
    assert not (tmp_path / "bad.png").exists()


def test_plot_main_binary_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_bytes(b"\xff\xfe\x00\x01" * 64)
    assert plot_main([str(bad)]) == 2
    assert "zodiaq-fw plot: error: " in _one_error_line(capsys)


def test_plot_main_without_matplotlib_says_how_to_get_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    csv_path = _synthetic_log(tmp_path / "run.csv", with_truth=False, n_rows=100)
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # `import matplotlib` now fails
    assert plot_main([str(csv_path)]) == 2
    line = _one_error_line(capsys)
    assert line == f"zodiaq-fw plot: {MATPLOTLIB_MISSING}", f"got {line!r}"
    assert "[plot]" in line, "the line names the extra to install"
    assert not (tmp_path / "run.png").exists()


def test_zodiaq_fw_plot_without_matplotlib_is_one_line_and_exit_2(tmp_path: Path) -> None:
    """Through the command line's own entry point, in a process where matplotlib cannot import."""
    csv_path = _synthetic_log(tmp_path / "run.csv", with_truth=False, n_rows=100)
    script = (
        "import sys; sys.modules['matplotlib'] = None; "
        "from zodiaq_fw.cli import main; sys.exit(main(sys.argv[1:]))"
    )
    done = subprocess.run(
        [sys.executable, "-c", script, "plot", str(csv_path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2, (done.returncode, done.stderr)
    assert done.stdout == ""
    lines = done.stderr.splitlines()
    assert lines == [f"zodiaq-fw plot: {MATPLOTLIB_MISSING}"], f"got {done.stderr!r}"
    assert not (tmp_path / "run.png").exists()


def _still_png(path: Path, rgb: tuple[int, int, int]) -> None:
    """A 16 x 8 one-colour PNG (filter 0 rows), written without any imaging library."""
    import zlib

    raw = b"".join(b"\x00" + bytes(rgb) * 16 for _ in range(8))

    def chunk(kind: bytes, data: bytes) -> bytes:
        crc = zlib.crc32(kind + data)
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", crc)

    path.write_bytes(
        _PNG_MAGIC
        + chunk(b"IHDR", struct.pack(">IIBBBBB", 16, 8, 8, 2, 0, 0, 0))
        + chunk(b"IDAT", zlib.compress(raw))
        + chunk(b"IEND", b"")
    )


def test_stills_of_the_run_are_found_and_shown_along_the_time_axis(tmp_path: Path) -> None:
    from zodiaq_fw.logs import read_telemetry
    from zodiaq_fw.tools.plot import _build_figure, find_stills

    csv = _synthetic_log(tmp_path / "telemetry.csv", with_truth=False)
    (tmp_path / "media").mkdir()
    _still_png(tmp_path / "media" / "still-0001.png", (200, 40, 40))
    _still_png(tmp_path / "media" / "still-0002.png", (40, 40, 200))
    events = [
        '{"t_s": 1.0, "kind": "start", "msg": "daemon running"}',
        # Written on the robot: the file has since moved to media/ beside the log.
        '{"t_s": 6.0, "kind": "camera", "msg": "still", "still": "/var/lib/zodiaq/media/'
        'still-0001.png", "taken_s": 5.98}',
        '{"t_s": 9.0, "kind": "camera", "msg": "still", "still": "'
        + str(tmp_path / "media" / "still-0002.png")
        + '", "taken_s": 9.0}',
        '{"t_s": 12.0, "kind": "camera", "msg": "still", "still": "/gone.png", "taken_s": 12.0}',
        '{"t_s": 13.0, "kind": "cam',  # cut short by a crash
    ]
    (tmp_path / "events.jsonl").write_text("\n".join(events) + "\n")
    stills = find_stills(csv)
    assert [(t, p.name) for t, p in stills] == [(5.98, "still-0001.png"), (9.0, "still-0002.png")]
    fig = _build_figure(read_telemetry(csv), "t", stills)
    titles = [ax.get_title(loc="left") for ax in fig.axes]
    assert "camera stills (2), tied to their times" in titles, titles
    out = plot_log(csv, tmp_path / "with-stills.png")
    assert _png_size(out) == (1200, 1050)
    plain = _build_figure(read_telemetry(csv), "t")
    assert not any("stills" in ax.get_title(loc="left") for ax in plain.axes)
