"""`zodiaq-fw plot`: one figure of a telemetry CSV (depth, heading, motor speeds, attitude, path).

The panels mirror the ZodiAq paper's figures: depth and heading against their setpoints, the 12
normalised motor speeds omega_i / omega_max as a colour band, roll/pitch, and (simulator logs with
ground truth) the path seen from above. Mode spans are shaded on the time axes. When the run's
camera took stills (events.jsonl beside the CSV names them; the files are looked for where the
event says, then in media/ beside the CSV), they are shown as thumbnails along the time axis.

Needs matplotlib, the `plot` extra: the robot's install leaves it out, and without it the command
says so in one line.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from zodiaq_fw.logs import read_telemetry

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

_PROG = "zodiaq-fw plot"
# The robot's install (systemd/install.sh) leaves the plotting stack out: the `plot` extra has it.
MATPLOTLIB_MISSING = (
    "matplotlib is not installed; plot a copy of the log on a laptop, or install the plot extra: "
    "sudo /opt/zodiaq/venv/bin/pip install '/opt/zodiaq/src[plot]'"
)
_MOTOR_COUNT = 12
_MAX_IMAGE_COLUMNS = 4000  # more than the figure's pixel width: resampling loses nothing visible
_MAX_MODE_SPANS = 300  # a flickering mode would otherwise draw thousands of patches
_MODE_COLOURS = {
    "IDLE": "0.55",
    "HOLD": "tab:green",
    "DIRECT": "tab:blue",
    "SURFACE": "tab:cyan",
    "FAILSAFE": "tab:red",
}
_OTHER_MODE_COLOURS = ("tab:orange", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan")
# Beyond this the unwrapped curve is several turns tall; fold it to 0..360 with breaks instead.
_MAX_UNWRAPPED_SPAN_DEG = 450.0
_TRUE_STYLE: dict[str, Any] = {"color": "black", "linewidth": 0.9, "alpha": 0.7}


def _wrap180(angle_deg: np.ndarray) -> np.ndarray:
    return (angle_deg + 180.0) % 360.0 - 180.0


def _unwrap_deg(angle_deg: np.ndarray) -> np.ndarray:
    """np.unwrap over the finite samples only (a single nan would otherwise poison the rest)."""
    out = np.full(angle_deg.shape, np.nan)
    finite = np.isfinite(angle_deg)
    out[finite] = np.unwrap(angle_deg[finite], period=360.0)
    return out


def heading_for_plot(heading_deg: np.ndarray, *others_deg: np.ndarray) -> tuple[np.ndarray, ...]:
    """Unwrap heading_deg and move each other series (setpoint, truth) onto the same branch.

    Returns (heading, *others) in degrees, continuous through 359 -> 0, so a heading that
    crosses north is not drawn as a vertical line and a setpoint of 0 deg sits next to a heading
    of 358 deg (drawn at 360), not 358 deg away. If heading_deg has no finite sample, the first
    other series is the reference.
    """
    heading = _unwrap_deg(np.asarray(heading_deg, dtype=float))
    reference = heading
    if not _has(heading) and others_deg:
        reference = _unwrap_deg(np.asarray(others_deg[0], dtype=float))
    placed = [
        reference + _wrap180(np.asarray(other, dtype=float) - reference) for other in others_deg
    ]
    return (heading, *placed)


def _fold_with_breaks(angle_deg: np.ndarray) -> np.ndarray:
    """angle mod 360 with the sample after each wrap set to nan, so no line crosses the plot."""
    folded = angle_deg % 360.0
    jumps = np.flatnonzero(np.abs(np.diff(folded)) > 180.0) + 1
    folded[jumps] = np.nan
    return folded


def _column(log: dict[str, np.ndarray | list[str]], name: str, n_rows: int) -> np.ndarray:
    """A numeric column, or all-nan when absent or textual (plots then simply omit it)."""
    values = log.get(name)
    if isinstance(values, np.ndarray):
        return values
    return np.full(n_rows, np.nan)


def _has(values: np.ndarray) -> bool:
    return bool(np.isfinite(values).any())


def _error_text(label: str, error: np.ndarray, unit: str, scale: float) -> str | None:
    """'label X / Y unit' (max |error|, rms) over the samples where the error is defined."""
    finite = error[np.isfinite(error)]
    if finite.size == 0:
        return None
    max_abs = float(np.max(np.abs(finite))) * scale
    rms = float(np.sqrt(np.mean(finite**2))) * scale
    return f"{label} {max_abs:.1f} / {rms:.1f} {unit}"


def _annotate(ax: Axes, lines: Sequence[str | None]) -> None:
    """Error statistics as the axes' right-hand title, where they cannot hide data."""
    text = ", ".join(line for line in lines if line)
    if text:
        ax.set_title(
            f"error to setpoint (max |e| / rms): {text}", fontsize=8.5, loc="right", color="0.25"
        )


def _mode_spans(t_s: np.ndarray, modes: Sequence[str]) -> list[tuple[str, float, float]]:
    """Runs of equal mode as (mode, start_s, end_s); each run ends where the next one starts."""
    spans: list[tuple[str, float, float]] = []
    start = 0
    for i in range(1, len(modes) + 1):
        if i == len(modes) or modes[i] != modes[start]:
            end_s = t_s[i] if i < len(modes) else t_s[-1]
            if modes[start]:
                spans.append((modes[start], float(t_s[start]), float(end_s)))
            start = i
    return spans


def _mode_colour(mode: str, seen: dict[str, str]) -> str:
    if mode not in seen:
        others = len([known for known in seen if known.upper() not in _MODE_COLOURS])
        seen[mode] = _MODE_COLOURS.get(
            mode.upper(), _OTHER_MODE_COLOURS[others % len(_OTHER_MODE_COLOURS)]
        )
    return seen[mode]


def _motor_image(t_s: np.ndarray, thr: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Resample the 12 x N speeds onto a uniform time grid (nearest sample; nan across gaps).

    imshow assumes uniform columns; a dropped tick or a pause in logging must show as a gap, not
    stretch its neighbours. Returns (matrix, left_s, right_s) for imshow's extent.
    """
    n_rows = t_s.size
    if n_rows == 1:
        return thr, float(t_s[0]) - 0.5, float(t_s[0]) + 0.5
    dt_s = float(np.median(np.diff(t_s)))
    if not dt_s > 0.0:
        dt_s = (float(t_s[-1]) - float(t_s[0])) / (n_rows - 1) or 1.0
    span_s = float(t_s[-1]) - float(t_s[0])
    n_columns = int(min(_MAX_IMAGE_COLUMNS, max(2, round(span_s / dt_s) + 1)))
    grid_s = np.linspace(float(t_s[0]), float(t_s[-1]), n_columns)
    step_s = grid_s[1] - grid_s[0]
    right = np.clip(np.searchsorted(t_s, grid_s), 1, n_rows - 1)
    left = right - 1
    nearest = np.where(grid_s - t_s[left] <= t_s[right] - grid_s, left, right)
    matrix = thr[:, nearest]
    gap = np.abs(t_s[nearest] - grid_s) > max(1.5 * dt_s, step_s)
    matrix[:, gap] = np.nan
    return matrix, float(grid_s[0]) - step_s / 2, float(grid_s[-1]) + step_s / 2


Still = tuple[float, Path]  # (loop time, the image's file)
_THUMB_MAX_PX = 150  # widest thumbnail on the figure
_STRIP_PX = 520  # a little under the time axes' width on the figure: thumbnails share it


def find_stills(csv_path: Path) -> list[Still]:
    """The camera's stills of the run whose telemetry is csv_path, from its events.jsonl: each
    still's time and file (where the event says, else in media/ beside the CSV); the ones whose
    file is not found are left out."""
    events = csv_path.with_name("events.jsonl")
    try:
        lines = events.read_text().splitlines()
    except OSError:
        return []
    stills = []
    for line in lines:
        try:
            event = json.loads(line)
            path, t_s = Path(event["still"]), float(event["taken_s"])
        except (ValueError, KeyError, TypeError):
            continue  # not a still's event (or a line cut short by a crash)
        for candidate in (path, csv_path.parent / "media" / path.name):
            if candidate.is_file():
                stills.append((t_s, candidate))
                break
    return stills


def _draw_stills(ax: Axes, stills: Sequence[Still]) -> None:
    """Thumbnails in time order, spread evenly along the strip, each tied by a line to its time
    on the axis (stills taken seconds apart would otherwise cover each other)."""
    from matplotlib.image import imread
    from matplotlib.offsetbox import AnnotationBbox, OffsetImage

    images = []
    for t_s, path in stills:
        try:
            images.append((t_s, imread(path)))
        except (OSError, ValueError, SyntaxError):
            continue  # a still cut short: the others are still worth showing
    for k, (t_s, image) in enumerate(images):
        width_px = min(_THUMB_MAX_PX, _STRIP_PX / len(images))
        thumb = OffsetImage(image, zoom=width_px / max(1, image.shape[1]))
        ax.add_artist(
            AnnotationBbox(
                thumb,
                (t_s, 1.0),
                xycoords=("data", "axes fraction"),
                xybox=((k + 0.5) / len(images), 0.42),
                boxcoords="axes fraction",
                frameon=False,
                arrowprops={"arrowstyle": "-", "color": "0.5", "linewidth": 0.7},
            )
        )
    ax.set_yticks([])
    ax.set_title(f"camera stills ({len(images)}), tied to their times", fontsize=10, loc="left")


def _build_figure(
    log: dict[str, np.ndarray | list[str]], title: str, stills: Sequence[Still] = ()
) -> Figure:
    from matplotlib import colormaps
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch
    from matplotlib.ticker import FuncFormatter, MultipleLocator

    t_raw = log["t_s"]
    if not isinstance(t_raw, np.ndarray):
        raise ValueError("column 't_s' is not numeric")
    keep = np.isfinite(t_raw)
    order = np.argsort(t_raw[keep], kind="stable")
    rows = np.flatnonzero(keep)[order]
    t_s = t_raw[rows]
    n_rows = t_s.size
    if n_rows == 0:
        raise ValueError("no telemetry rows with a time stamp")

    def col(name: str) -> np.ndarray:
        return _column(log, name, t_raw.size)[rows]

    true_x, true_y = col("true_x_m"), col("true_y_m")
    with_path = _has(true_x) and _has(true_y)

    fig = Figure(figsize=(12.0, 10.5 if stills else 9.0), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(
        5 if stills else 4,
        3 if with_path else 2,
        width_ratios=[1.0, 0.018, 0.62] if with_path else [1.0, 0.018],
        height_ratios=[1.0, 1.0, 1.0, 0.7, 0.9] if stills else [1.0, 1.0, 1.0, 0.7],
    )
    ax_depth = fig.add_subplot(grid[0, 0])
    ax_heading = fig.add_subplot(grid[1, 0], sharex=ax_depth)
    ax_motors = fig.add_subplot(grid[2, 0], sharex=ax_depth)
    ax_attitude = fig.add_subplot(grid[3, 0], sharex=ax_depth)
    ax_colourbar = fig.add_subplot(grid[2, 1])
    time_axes = (ax_depth, ax_heading, ax_attitude)
    if stills:
        _draw_stills(fig.add_subplot(grid[4, 0], sharex=ax_depth), stills)

    # Mode shading first, so the lines are drawn over it.
    mode_handles: list[Patch] = []
    modes = log.get("mode")
    if isinstance(modes, list):
        spans = _mode_spans(t_s, [modes[i] for i in rows])
        if len(spans) <= _MAX_MODE_SPANS:
            colours: dict[str, str] = {}
            for mode, start_s, end_s in spans:
                colour = _mode_colour(mode, colours)
                for ax in time_axes:
                    ax.axvspan(start_s, end_s, color=colour, alpha=0.10, linewidth=0)
            mode_handles = [
                Patch(color=colour, alpha=0.25, label=mode) for mode, colour in colours.items()
            ]

    # 1. depth, positive down, so the axis is inverted.
    depth, depth_sp, true_depth = col("depth_m"), col("depth_sp_m"), col("true_depth_m")
    if _has(depth):
        ax_depth.plot(t_s, depth, color="tab:blue", linewidth=1.3, label="depth (estimate)")
    if _has(depth_sp):
        ax_depth.plot(
            t_s, depth_sp, color="tab:red", linestyle="--", drawstyle="steps-post", label="setpoint"
        )
    if _has(true_depth):
        ax_depth.plot(t_s, true_depth, label="true depth", **_TRUE_STYLE)
    ax_depth.invert_yaxis()
    ax_depth.set_ylabel("depth [m]")
    ax_depth.set_title("depth", fontsize=10, loc="left")
    _annotate(
        ax_depth,
        [
            _error_text("estimate", depth - depth_sp, "cm", 100.0),
            _error_text("true", true_depth - depth_sp, "cm", 100.0),
        ],
    )
    handles, _ = ax_depth.get_legend_handles_labels()
    if handles or mode_handles:
        ax_depth.legend(handles=[*handles, *mode_handles], loc="upper right", fontsize=8.5, ncol=2)

    # 2. heading, unwrapped around the measurement so crossing north stays continuous.
    heading, heading_sp, true_heading = (
        col("heading_deg"),
        col("heading_sp_deg"),
        col("true_heading_deg"),
    )
    heading_u, heading_sp_u, true_heading_u = heading_for_plot(heading, heading_sp, true_heading)
    unwrapped = np.concatenate([heading_u, heading_sp_u, true_heading_u])
    folded = _has(unwrapped) and (
        float(np.nanmax(unwrapped) - np.nanmin(unwrapped)) > _MAX_UNWRAPPED_SPAN_DEG
    )
    if folded:
        heading_u, heading_sp_u, true_heading_u = (
            _fold_with_breaks(series) for series in (heading_u, heading_sp_u, true_heading_u)
        )
    if _has(heading_u):
        ax_heading.plot(t_s, heading_u, color="tab:blue", linewidth=1.3, label="heading")
    if _has(heading_sp_u):
        ax_heading.plot(
            t_s,
            heading_sp_u,
            color="tab:red",
            linestyle="--",
            drawstyle="steps-post",
            label="setpoint",
        )
    if _has(true_heading_u):
        ax_heading.plot(t_s, true_heading_u, label="true heading", **_TRUE_STYLE)
    ax_heading.set_ylabel("heading [deg]")
    if folded:
        ax_heading.set_ylim(0.0, 360.0)
    elif _has(unwrapped):
        # The curve is unwrapped; tick labels fold back to 0..360 so they read as compass.
        ax_heading.yaxis.set_major_formatter(FuncFormatter(lambda value, _: f"{value % 360.0:g}"))
    low_deg, high_deg = ax_heading.get_ylim()
    if high_deg - low_deg > 120.0:
        ax_heading.yaxis.set_major_locator(MultipleLocator(90.0))
    ax_heading.set_title("compass heading", fontsize=10, loc="left")
    _annotate(
        ax_heading,
        [
            _error_text("estimate", _wrap180(heading - heading_sp), "deg", 1.0),
            _error_text("true", _wrap180(true_heading - heading_sp), "deg", 1.0),
        ],
    )
    if ax_heading.get_legend_handles_labels()[0]:
        ax_heading.legend(loc="best", fontsize=8.5)

    # 3. motor speeds omega_i / omega_max as a 12 x N colour band, M1 on top.
    thr = np.vstack([col(f"thr_{i}") for i in range(1, _MOTOR_COUNT + 1)])
    matrix, left_s, right_s = _motor_image(t_s, thr)
    cmap = colormaps["RdBu_r"].with_extremes(bad="0.85")
    image = ax_motors.imshow(
        matrix,
        aspect="auto",
        interpolation="nearest",
        cmap=cmap,
        vmin=-1.0,
        vmax=1.0,
        extent=(left_s, right_s, _MOTOR_COUNT + 0.5, 0.5),
    )
    ax_motors.set_yticks(range(1, _MOTOR_COUNT + 1), [f"M{i}" for i in range(1, _MOTOR_COUNT + 1)])
    ax_motors.tick_params(axis="y", labelsize=8)
    ax_motors.set_ylabel("motor")
    ax_motors.set_title(
        "motor speed \u03c9/\u03c9max (+ = right-handed about the outward face normal)",
        fontsize=10,
        loc="left",
    )
    colourbar = fig.colorbar(image, cax=ax_colourbar, ticks=[-1.0, -0.8, -0.5, 0.0, 0.5, 0.8, 1.0])
    colourbar.set_label("\u03c9/\u03c9max")
    colourbar.ax.tick_params(labelsize=8)

    # 4. roll and pitch.
    for name, colour, label in (("roll", "tab:purple", "roll"), ("pitch", "tab:orange", "pitch")):
        values, truth = col(f"{name}_deg"), col(f"true_{name}_deg")
        if _has(values):
            ax_attitude.plot(t_s, values, color=colour, linewidth=1.1, label=label)
        if _has(truth):
            ax_attitude.plot(
                t_s, truth, color=colour, linewidth=0.8, linestyle=":", label=f"true {label}"
            )
    if ax_attitude.get_lines():
        ax_attitude.axhline(0.0, color="0.5", linewidth=0.6)
    ax_attitude.set_ylabel("attitude [deg]")
    ax_attitude.set_xlabel("t [s]")
    if ax_attitude.get_legend_handles_labels()[0]:
        ax_attitude.legend(loc="upper right", fontsize=8, ncol=4)

    for ax in (ax_depth, ax_heading, ax_attitude):
        ax.grid(True, linewidth=0.5, alpha=0.5)
        if not ax.get_lines():
            ax.text(0.5, 0.5, "no data", transform=ax.transAxes, ha="center", color="0.5")
    for ax in (ax_depth, ax_heading, ax_motors):
        ax.tick_params(labelbottom=False)
    ax_depth.set_xlim(float(t_s[0]), float(t_s[-1]) if n_rows > 1 else float(t_s[0]) + 1.0)

    # 5. path from above (simulator truth): x east, y north.
    if with_path:
        ax_path = fig.add_subplot(grid[:, 2])
        ax_path.plot(true_x, true_y, color="tab:blue", linewidth=1.3, label="path (truth)")
        finite = np.flatnonzero(np.isfinite(true_x) & np.isfinite(true_y))
        first, last = finite[0], finite[-1]
        # Start as a ring, end filled on top: a closed path (square test) still shows both.
        ax_path.plot(
            true_x[first],
            true_y[first],
            "o",
            ms=11,
            mfc="none",
            mec="tab:green",
            mew=2.2,
            label="start",
        )
        ax_path.plot(true_x[last], true_y[last], "s", color="tab:red", ms=6, label="end")
        compass = true_heading if _has(true_heading) else heading
        arrows = finite[np.isfinite(compass[finite])]
        if arrows.size:
            arrows = arrows[:: max(1, arrows.size // 12)]
            heading_rad = np.radians(compass[arrows])
            # Compass heading is clockwise from north: east = sin, north = cos.
            ax_path.quiver(
                true_x[arrows],
                true_y[arrows],
                np.sin(heading_rad),
                np.cos(heading_rad),
                color="0.3",
                width=0.006,
                scale=22,
            )
        ax_path.set_aspect("equal", adjustable="datalim")
        ax_path.set_xlabel("x east [m]")
        ax_path.set_ylabel("y north [m]")
        ax_path.set_title("path from above (truth; arrows: heading)", fontsize=10, loc="left")
        ax_path.grid(True, linewidth=0.5, alpha=0.5)
        ax_path.legend(loc="best", fontsize=8.5)

    duration_s = float(t_s[-1] - t_s[0])
    fig.suptitle(f"{title}  ({duration_s:.1f} s, {n_rows} rows)", fontsize=12)
    return fig


def plot_log(csv_path: Path | str, out_png: Path | str, title: str | None = None) -> Path:
    """Render csv_path (a telemetry CSV) to out_png (12 x 9 in at 100 dpi); returns out_png.

    Raises OSError if a file cannot be read or written, ValueError if the CSV is empty or is not
    a telemetry log.
    """
    csv_path, out_png = Path(csv_path), Path(out_png)
    log = read_telemetry(csv_path)
    fig = _build_figure(
        log,
        title if title is not None else f"ZodiAq telemetry: {csv_path.name}",
        find_stills(csv_path),
    )
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, format="png", dpi=100)
    return out_png


def plot_main(argv: list[str]) -> int:
    """`zodiaq-fw plot LOG.csv [-o FIG.png] [--title T]`; 0 on success, 2 with one stderr line."""
    parser = argparse.ArgumentParser(prog=_PROG, description="Plot a ZodiAq telemetry CSV.")
    parser.add_argument("log", type=Path, metavar="LOG.csv", help="telemetry CSV from a run")
    parser.add_argument(
        "-o", "--output", type=Path, default=None, help="PNG to write (default: LOG.png beside it)"
    )
    parser.add_argument("--title", default=None, help="figure title (default: the file name)")
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse has already printed usage; the caller wants a code
        return exc.code if isinstance(exc.code, int) else 2
    if not _have_matplotlib():
        print(f"{_PROG}: {MATPLOTLIB_MISSING}", file=sys.stderr)
        return 2
    out_png = args.output if args.output is not None else args.log.with_suffix(".png")
    try:
        written = plot_log(args.log, out_png, title=args.title)
    except (OSError, ValueError) as err:
        detail = str(err) if isinstance(err, ValueError) else _os_error_text(err)
        print(f"{_PROG}: error: {' '.join(detail.split())}", file=sys.stderr)
        return 2
    print(f"wrote {written}")
    return 0


def _have_matplotlib() -> bool:
    """Whether matplotlib imports: False only if it is missing (a broken one raises)."""
    try:
        import matplotlib  # noqa: F401
    except ModuleNotFoundError as err:
        if err.name != "matplotlib":
            raise
        return False
    return True


def _os_error_text(err: OSError) -> str:
    """'path: reason' without the errno prefix that str(OSError) carries."""
    reason = err.strerror or str(err)
    return f"{err.filename}: {reason}" if err.filename else reason
