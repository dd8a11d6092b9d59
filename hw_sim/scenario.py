"""Scenario files: what the operator sends and what is done to the robot, at simulated times.

A scenario is YAML (keys in the README), read with the firmware config's YAML rules
(zodiaq_fw.config.load_yaml); loading checks every key and value and fails with one line naming
the key path. Commands are checked at load time against the limits the daemon would apply under
the firmware config the scenario runs with (the shipped one, or --config, with the scenario's
``config:`` overrides merged in), so a command the robot would refuse is refused before the run,
not reported after it. Times are seconds after the daemon is ready (sensors answering), so a
scenario does not depend on how long start-up takes.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Mapping
from collections.abc import Set as AbstractSet
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from hw_sim.camera import SIM_FPS, Coral
from hw_sim.faults import FAULT_KINDS
from hw_sim.plant import PRESETS, PlantParams
from hw_sim.world import FAULT_DEVICES
from zodiaq_fw.config import Config, load_config, load_yaml
from zodiaq_fw.daemon import command_limits
from zodiaq_fw.errors import ConfigError
from zodiaq_fw.link.commands import (
    AccelCommand,
    Command,
    CommandLimits,
    DepthCommand,
    MotorsCommand,
    RotateCommand,
    validate,
)
from zodiaq_fw.link.registry import command_from_mapping, field_problem
from zodiaq_fw.tools.surface_client import DEFAULT_RETRIES

SHIPPED_CONFIG = Path(__file__).resolve().parent.parent / "config" / "zodiaq.yaml"
"""The firmware config a scenario is checked against unless told otherwise."""

MAX_DURATION_S = 86_400.0
"""Longest scenario (s): a day of simulated time is minutes of wall time."""
SEED_MAX = 2**32 - 1
MAX_ATTACK_COUNT = 100_000
MAX_RETRIES = DEFAULT_RETRIES  # every attempt one command number holds (link/delivery.py)
MAX_START_DEPTH_M = 100.0
MAX_RATE_PER_MIN = 100.0
"""Fastest humidity (%RH/min) or temperature (C/min) rise of a leak or heat event."""

ATTACKS = ("replay", "replay_last", "forge", "garbage")
SIGNALS = ("TERM", "INT", "HUP", "QUIT", "KILL")

_NAME = re.compile(r"[A-Za-z0-9_-][A-Za-z0-9._-]{0,63}")
"""A run's directory is <log-dir>/<name>-seed<N>: a plain file name, never a path."""


class ScenarioError(ValueError):
    """A scenario file is unreadable or invalid (one line, naming the key path)."""

    def __init__(self, message: str) -> None:
        # A key or value from the file may hold a line break or another control character: it is
        # shown escaped ("\\n"), so the message stays one line.
        super().__init__("".join(c if c.isprintable() else repr(c)[1:-1] for c in message))


@dataclass(frozen=True)
class TimedCommand:
    at_s: float
    command: Command
    settle_s: float = 0.0  # errors are not scored for this long after the command
    broadcast: bool = False  # one Nanomodem broadcast to every robot (cmd: emergency), no reply


@dataclass(frozen=True)
class TimedEvent:
    """An external push (force at the GC, world frame, N) or twist (yaw torque, N m)."""

    at_s: float
    duration_s: float
    force_n: tuple[float, float, float] = (0.0, 0.0, 0.0)
    torque_nm: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class LinkParams:
    """The water between the surface station and the robot (hw_sim/acoustic.py)."""

    loss: float = 0.0  # probability a packet is lost
    corrupt: float = 0.0  # probability each byte of a delivered packet is corrupted
    range_m: float | None = None  # beyond this, packets are lost
    retries: int = DEFAULT_RETRIES  # the console's retries of a command without reply


@dataclass(frozen=True)
class TimedAttack:
    """An attacker modem: replay every frame heard so far, or forged frames, or random bytes."""

    at_s: float
    attack: str  # replay | replay_last | forge | garbage
    count: int


@dataclass(frozen=True)
class TimedFault:
    """A simulated part misbehaves for duration_s (s): device in hw_sim.world.FAULT_DEVICES,
    kind in hw_sim.faults.FAULT_KINDS (what each does: hw_sim/faults.py, hw_sim/modem.py)."""

    at_s: float
    device: str
    kind: str
    duration_s: float


@dataclass(frozen=True)
class TimedLeak:
    """Humidity inside the hull starts rising at rh_pct_per_min (%RH/min)."""

    at_s: float
    rh_pct_per_min: float


@dataclass(frozen=True)
class TimedHeat:
    """The hull temperature starts rising at c_per_min (C/min)."""

    at_s: float
    c_per_min: float


@dataclass(frozen=True)
class TimedSignal:
    """A signal to the daemon: TERM, INT, HUP, QUIT, or KILL (then restarted as systemd would)."""

    at_s: float
    signal: str


@dataclass(frozen=True)
class TimedSilence:
    """The water carries nothing for duration_s (s)."""

    at_s: float
    duration_s: float


@dataclass(frozen=True)
class TimedDisk:
    """The robot's free disk becomes free_mb (MB): the camera's disk floor."""

    at_s: float
    free_mb: float


MAX_CORAL = 16
MAX_POOL_HALF_M = 100.0
DEFAULT_DISK_FREE_MB = 20_000.0
MAX_DISK_MB = 1e9


@dataclass(frozen=True)
class WorldParams:
    """What the camera sees and writes to (hw_sim/camera.py): the pool, coral, camera, disk."""

    coral: tuple[Coral, ...] = ()
    pool_half_m: float = 5.0  # the walls stand at x, y = +-pool_half_m
    camera: bool = True  # false: the robot has no camera (picamera2 absent)
    camera_fps: float = SIM_FPS  # frames rendered per second of simulated time while recording
    disk_free_mb: float = DEFAULT_DISK_FREE_MB


@dataclass(frozen=True)
class Scenario:
    name: str
    duration_s: float
    seed: int
    start_depth_m: float
    start_heading_deg: float
    plant: PlantParams  # the design's robot with the scenario's overrides (see plant_for)
    commands: tuple[TimedCommand, ...]
    events: tuple[TimedEvent, ...] = field(default=())
    attacks: tuple[TimedAttack, ...] = field(default=())
    faults: tuple[TimedFault, ...] = field(default=())
    leaks: tuple[TimedLeak, ...] = field(default=())
    heats: tuple[TimedHeat, ...] = field(default=())
    signals: tuple[TimedSignal, ...] = field(default=())
    silences: tuple[TimedSilence, ...] = field(default=())
    disks: tuple[TimedDisk, ...] = field(default=())
    world: WorldParams = field(default_factory=WorldParams)
    # The scenario's config:, to deep-merge over the firmware config (checked at load time).
    config_overrides: Mapping[str, Any] = field(default_factory=dict)
    link: LinkParams = field(default_factory=LinkParams)
    score_from_s: float = 0.0
    zeroed_on_deck: bool = True  # the robot's depth zero was taken at the surface before the run
    plant_preset: str | None = None  # plant: {preset: as_built}: a robot drawn from the run's seed
    plant_overrides: Mapping[str, Any] = field(default_factory=dict)

    def plant_for(self, seed: int) -> PlantParams:
        """The robot and the weather of a run with this seed.

        The preset (if any) drawn from seed, the day's air pressure drawn in 990..1035 hPa and
        its drift in -1.5..1.5 hPa/h (unless the scenario sets them), then the overrides.
        """
        base = PlantParams.as_built(seed) if self.plant_preset is not None else PlantParams()
        weather = np.random.default_rng([seed, 0xAE7])
        drawn = {
            "surface_pressure_pa": float(weather.uniform(99_000.0, 103_500.0)),
            "pressure_drift_pa_per_h": float(weather.uniform(-150.0, 150.0)),
        }
        return PlantParams.with_overrides({**drawn, **self.plant_overrides}, base=base)


# A command mapping's keys besides the command's own (zodiaq_fw.link.registry).
_TIMING_KEYS = frozenset({"at_s", "settle_s", "beyond_limits"})


def _shown(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:76] + " ..."


def _fail(where: str, problem: str) -> ScenarioError:
    return ScenarioError(f"{where.rstrip(':')}: {problem}")


def _number(
    where: str,
    value: Any,
    low: float | None = None,
    high: float | None = None,
    *,
    above: float | None = None,
    high_is: str = "",
) -> float:
    """value as a float, >= low, > above, <= high (high_is names the bound in messages)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise _fail(where, f"expected a number, got {_shown(value)}")
    if low is not None and value < low:
        raise _fail(where, f"must be >= {low:g}, got {_shown(value)}")
    if above is not None and value <= above:
        raise _fail(where, f"must be > {above:g}, got {_shown(value)}")
    if high is not None and value > high:
        raise _fail(where, f"must be <= {high:g}{high_is}, got {_shown(value)}")
    return float(value)


def _whole(where: str, value: Any, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise _fail(where, f"expected a whole number {low}..{high}, got {_shown(value)}")
    return value


def _flag(where: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise _fail(where, f"expected true or false, got {_shown(value)}")
    return value


def _choice(where: str, value: Any, allowed: tuple[str, ...], what: str) -> str:
    if not isinstance(value, str) or value not in allowed:
        raise _fail(where, f"unknown {what} {_shown(value)}; allowed: {', '.join(allowed)}")
    return value


def _vector(where: str, value: Any) -> tuple[float, float, float]:
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        raise _fail(where, f"expected a list of 3 numbers, got {_shown(value)}")
    x, y, z = (_number(f"{where}[{i}]", v) for i, v in enumerate(value))
    return x, y, z


def _mapping(
    where: str, value: Any, allowed: AbstractSet[str], required: AbstractSet[str] = frozenset()
) -> dict[str, Any]:
    if not isinstance(value, Mapping):
        raise _fail(where, f"expected a mapping, got {_shown(value)}")
    sep = " " if where.endswith(":") else "."
    unknown = sorted(str(k) for k in value if k not in allowed)
    if unknown:
        raise _fail(
            f"{where}{sep}{unknown[0]}", f"unknown key; allowed: {', '.join(sorted(allowed))}"
        )
    missing = sorted(required - set(value))
    if missing:
        raise _fail(f"{where}{sep}{missing[0]}", "missing key")
    return dict(value)


def _optional(body: Mapping[str, Any], key: str, empty: Any) -> Any:
    """body[key], or empty when the key is absent or null (a falsy 0 or '' is still checked)."""
    value = body.get(key)
    return empty if value is None else value


def _at(where: str, body: Mapping[str, Any], duration_s: float) -> float:
    return _number(f"{where}.at_s", body["at_s"], 0.0, duration_s, high_is=" (duration_s)")


def _beyond(cmd: Command, limits: CommandLimits) -> tuple[str, str, str]:
    """(key, value, what the robot accepts) for a command validate() refuses."""
    match cmd:
        case DepthCommand(depth_m=depth_m):
            return "depth_m", f"{depth_m:g}", f"0..{limits.max_depth_m:g} m (safety.max_depth_m)"
        case RotateCommand(delta_deg=delta_deg):
            return (
                "delta_deg",
                f"{delta_deg:g}",
                f"-{limits.max_rotate_deg:g}..{limits.max_rotate_deg:g} deg",
            )
        case AccelCommand(x_mps2=x, y_mps2=y, duration_s=duration_s):
            if math.hypot(x, y) > limits.max_accel_mps2:
                return (
                    "x_mps2",
                    f"({x:g}, {y:g})",
                    f"hypot(x_mps2, y_mps2) <= {limits.max_accel_mps2:g} m/s^2",
                )
            return "duration_s", f"{duration_s:g}", f"0 < duration_s <= {limits.max_duration_s:g} s"
        case MotorsCommand(throttles=throttles):
            motor, throttle = next(
                (m, t) for m, t in enumerate(throttles, start=1) if abs(t) > limits.cap
            )
            return (
                f"throttles.{motor}",
                f"{throttle:g}",
                f"-{limits.cap:g}..{limits.cap:g} (motors.cap)",
            )
    return "cmd", repr(cmd), "a command the robot accepts"


def _check_sendable(where: str, cmd: Command, limits: CommandLimits, beyond: bool) -> None:
    """Refuse what the robot would NAK for its values, unless beyond_limits says it should, and
    always what no command frame can carry."""
    reason = validate(cmd, limits)
    if reason is not None and not beyond:
        key, value, allowed = _beyond(cmd, limits)
        raise _fail(
            f"{where}.{key}",
            f"{value} is beyond the robot's limits (it would answer NAK {reason.name}); "
            f"allowed: {allowed} (or beyond_limits: true to send it anyway)",
        )
    if reason is None and beyond:
        raise _fail(f"{where}.beyond_limits", "the command is within the robot's limits")
    if (unfit := field_problem(cmd)) is not None:
        key, problem = unfit
        raise _fail(f"{where}.{key}", f"cannot be sent in a command frame: {problem}")


def _command(where: str, raw: Any, duration_s: float, limits: CommandLimits) -> TimedCommand:
    """One of commands: {at_s, cmd: NAME, <its arguments>, settle_s, beyond_limits}."""
    try:
        entry, command = command_from_mapping(where, raw, _TIMING_KEYS)
    except ValueError as err:
        raise ScenarioError(str(err)) from None
    if "at_s" not in raw:
        raise _fail(f"{where}.at_s", "missing key")
    at_s = _at(where, raw, duration_s)
    settle_s = _number(
        f"{where}.settle_s", raw.get("settle_s", 0.0), 0.0, duration_s, high_is=" (duration_s)"
    )
    beyond = _flag(f"{where}.beyond_limits", raw.get("beyond_limits", False))
    _check_sendable(where, command, limits, beyond)
    return TimedCommand(at_s, command, settle_s, broadcast=entry.broadcast)


def _attack(where: str, raw: Any, duration_s: float) -> TimedAttack:
    body = _mapping(where, raw, {"at_s", "attack", "count"}, {"at_s", "attack", "count"})
    attack = _choice(f"{where}.attack", body["attack"], ATTACKS, "attack")
    count = _whole(f"{where}.count", body["count"], 1, MAX_ATTACK_COUNT)
    return TimedAttack(_at(where, body, duration_s), attack, count)


def _push(where: str, raw: Any, duration_s: float) -> TimedEvent:
    body = _mapping(
        where, raw, {"at_s", "duration_s", "push_n", "twist_nm"}, {"at_s", "duration_s"}
    )
    at_s = _at(where, body, duration_s)
    lasts_s = _number(f"{where}.duration_s", body["duration_s"], 0.0)
    if "push_n" in body:
        return TimedEvent(at_s, lasts_s, force_n=_vector(f"{where}.push_n", body["push_n"]))
    twist = _number(f"{where}.twist_nm", body["twist_nm"])
    return TimedEvent(at_s, lasts_s, torque_nm=(0.0, 0.0, twist))


def _fault(where: str, raw: Any, duration_s: float) -> TimedFault:
    body = _mapping(where, raw, {"at_s", "fault"}, {"at_s", "fault"})
    keys = {"device", "kind", "duration_s"}
    fault = _mapping(f"{where}.fault", body["fault"], keys, keys)
    return TimedFault(
        _at(where, body, duration_s),
        _choice(f"{where}.fault.device", fault["device"], FAULT_DEVICES, "device"),
        _choice(f"{where}.fault.kind", fault["kind"], FAULT_KINDS, "fault kind"),
        _number(
            f"{where}.fault.duration_s",
            fault["duration_s"],
            high=duration_s,
            above=0.0,
            high_is=" (duration_s)",
        ),
    )


def _rate(where: str, raw: Any, kind: str, key: str, duration_s: float) -> tuple[float, float]:
    """(at_s, rate) of a leak or heat event: {at_s, <kind>: {<key>: rate}}."""
    body = _mapping(where, raw, {"at_s", kind}, {"at_s", kind})
    rate = _mapping(f"{where}.{kind}", body[kind], {key}, {key})[key]
    return (
        _at(where, body, duration_s),
        _number(f"{where}.{kind}.{key}", rate, high=MAX_RATE_PER_MIN, above=0.0),
    )


def _signal(where: str, raw: Any, duration_s: float) -> TimedSignal:
    body = _mapping(where, raw, {"at_s", "signal"}, {"at_s", "signal"})
    signal = _choice(f"{where}.signal", body["signal"], SIGNALS, "signal")
    return TimedSignal(_at(where, body, duration_s), signal)


def _silence(where: str, raw: Any, duration_s: float) -> TimedSilence:
    body = _mapping(where, raw, {"at_s", "link_silence_s"}, {"at_s", "link_silence_s"})
    lasts_s = _number(
        f"{where}.link_silence_s",
        body["link_silence_s"],
        high=duration_s,
        above=0.0,
        high_is=" (duration_s)",
    )
    return TimedSilence(_at(where, body, duration_s), lasts_s)


def _disk(where: str, raw: Any, duration_s: float) -> TimedDisk:
    body = _mapping(where, raw, {"at_s", "disk_free_mb"}, {"at_s", "disk_free_mb"})
    return TimedDisk(
        _at(where, body, duration_s),
        _number(f"{where}.disk_free_mb", body["disk_free_mb"], 0.0, MAX_DISK_MB),
    )


def _coral(where: str, raw: Any) -> Coral:
    body = _mapping(where, raw, {"x", "y", "z", "r"}, {"x", "y", "z", "r"})
    x, y = (_number(f"{where}.{k}", body[k], -MAX_POOL_HALF_M, MAX_POOL_HALF_M) for k in "xy")
    z = _number(f"{where}.z", body["z"], -MAX_START_DEPTH_M, 0.0)
    return Coral(x, y, z, _number(f"{where}.r", body["r"], above=0.0, high=10.0))


def _world(where: str, raw: Any) -> WorldParams:
    keys = {"coral", "pool_half_m", "camera", "camera_fps", "disk_free_mb"}
    body = _mapping(where, raw, keys)
    coral = _optional(body, "coral", [])
    if not isinstance(coral, list) or len(coral) > MAX_CORAL:
        raise _fail(f"{where}.coral", f"expected a list of at most {MAX_CORAL} {{x, y, z, r}}")
    d = WorldParams()
    return WorldParams(
        coral=tuple(_coral(f"{where}.coral[{i}]", c) for i, c in enumerate(coral)),
        pool_half_m=_number(
            f"{where}.pool_half_m", body.get("pool_half_m", d.pool_half_m), 0.5, MAX_POOL_HALF_M
        ),
        camera=_flag(f"{where}.camera", body.get("camera", d.camera)),
        camera_fps=_number(f"{where}.camera_fps", body.get("camera_fps", d.camera_fps), 0.1, 30.0),
        disk_free_mb=_number(
            f"{where}.disk_free_mb", body.get("disk_free_mb", d.disk_free_mb), 0.0, MAX_DISK_MB
        ),
    )


# The key that says what an event is; push_n and twist_nm are the two forms of a TimedEvent.
_EVENT_KINDS = (
    "push_n",
    "twist_nm",
    "attack",
    "fault",
    "leak",
    "heat",
    "signal",
    "link_silence_s",
    "disk_free_mb",
)


@dataclass
class _Events:
    pushes: list[TimedEvent] = field(default_factory=list)
    attacks: list[TimedAttack] = field(default_factory=list)
    faults: list[TimedFault] = field(default_factory=list)
    leaks: list[TimedLeak] = field(default_factory=list)
    heats: list[TimedHeat] = field(default_factory=list)
    signals: list[TimedSignal] = field(default_factory=list)
    silences: list[TimedSilence] = field(default_factory=list)
    disks: list[TimedDisk] = field(default_factory=list)


def _events(where: str, raw: Any, duration_s: float) -> _Events:
    if not isinstance(raw, list):
        raise _fail(where, "expected a list")
    found = _Events()
    for i, event in enumerate(raw):
        at = f"{where}[{i}]"
        kinds = [k for k in _EVENT_KINDS if isinstance(event, Mapping) and k in event]
        if len(kinds) != 1:
            raise _fail(at, f"give exactly one of {', '.join(_EVENT_KINDS)}; got {_shown(event)}")
        match kinds[0]:
            case "push_n" | "twist_nm":
                found.pushes.append(_push(at, event, duration_s))
            case "attack":
                found.attacks.append(_attack(at, event, duration_s))
            case "fault":
                found.faults.append(_fault(at, event, duration_s))
            case "leak":
                found.leaks.append(
                    TimedLeak(*_rate(at, event, "leak", "rh_pct_per_min", duration_s))
                )
            case "heat":
                found.heats.append(TimedHeat(*_rate(at, event, "heat", "c_per_min", duration_s)))
            case "signal":
                found.signals.append(_signal(at, event, duration_s))
            case "disk_free_mb":
                found.disks.append(_disk(at, event, duration_s))
            case _:
                found.silences.append(_silence(at, event, duration_s))
    return found


def _link(where: str, raw: Any) -> LinkParams:
    body = _mapping(where, raw, {"loss", "corrupt", "range_m", "retries"})
    loss = _number(f"{where}.loss", body.get("loss", 0.0), 0.0, 1.0)
    corrupt = _number(f"{where}.corrupt", body.get("corrupt", 0.0), 0.0, 1.0)
    range_m = body.get("range_m")
    return LinkParams(
        loss,
        corrupt,
        None if range_m is None else _number(f"{where}.range_m", range_m, 0.0),
        _whole(f"{where}.retries", body.get("retries", LinkParams.retries), 0, MAX_RETRIES),
    )


def _name(where: str, value: Any) -> str:
    if not isinstance(value, str) or _NAME.fullmatch(value) is None:
        raise _fail(
            where,
            f"expected a plain file name (letters, digits, - _ . ; not starting with a dot; "
            f"at most 64 characters), got {_shown(value)}",
        )
    return value


def _config(source: str, overrides: Any, config_path: str | os.PathLike[str]) -> Config:
    """The firmware config the scenario runs with: config_path with overrides merged in."""
    if not isinstance(overrides, Mapping):
        raise _fail(f"{source}: config", f"expected a mapping, got {_shown(overrides)}")
    cfg = load_config(config_path)  # a broken --config is its own error, not the scenario's
    if not overrides:
        return cfg
    try:
        return load_config(config_path, overrides, overrides_source=source)
    except ConfigError as err:
        raise ScenarioError(str(err)) from None


_TOP_KEYS = {
    "zeroed_on_deck",
    "name",
    "duration_s",
    "seed",
    "start",
    "plant",
    "link",
    "config",
    "commands",
    "events",
    "score_from_s",
    "world",
}


def parse_scenario(
    data: Any, source: str, config_path: str | os.PathLike[str] = SHIPPED_CONFIG
) -> Scenario:
    """Validate a scenario mapping; every error names `source` and the key path.

    Commands are checked against the limits of config_path with the scenario's ``config:``
    merged in; a broken config_path raises ConfigError.
    """
    body = _mapping(f"{source}:", data, _TOP_KEYS, {"name", "duration_s", "commands"})
    name = _name(f"{source}: name", body["name"])
    duration_s = _number(f"{source}: duration_s", body["duration_s"], 1.0, MAX_DURATION_S)
    start = _mapping(f"{source}: start", body.get("start", {}), {"depth_m", "heading_deg"})
    plant_overrides = _optional(body, "plant", {})
    if not isinstance(plant_overrides, Mapping):
        raise _fail(f"{source}: plant", f"expected a mapping, got {_shown(plant_overrides)}")
    plant_overrides = dict(plant_overrides)
    preset = plant_overrides.pop("preset", None)
    if preset is not None:
        _choice(f"{source}: plant.preset", preset, PRESETS, "plant preset")
    try:
        plant = PlantParams.with_overrides(plant_overrides)
        if preset is not None:
            PlantParams.with_overrides(plant_overrides, base=PlantParams.as_built(0))
    except ValueError as err:
        raise _fail(source, str(err)) from err
    overrides = _optional(body, "config", {})
    limits = command_limits(_config(source, overrides, config_path))
    commands = body["commands"]
    if not isinstance(commands, list):
        raise _fail(f"{source}: commands", "expected a list")
    events = _events(f"{source}: events", _optional(body, "events", []), duration_s)
    return Scenario(
        name=name,
        duration_s=duration_s,
        seed=_whole(f"{source}: seed", body.get("seed", 1), 0, SEED_MAX),
        start_depth_m=_number(
            f"{source}: start.depth_m", start.get("depth_m", 1.0), -0.5, MAX_START_DEPTH_M
        ),
        start_heading_deg=_number(f"{source}: start.heading_deg", start.get("heading_deg", 0.0)),
        plant=plant,
        plant_preset=preset,
        plant_overrides=plant_overrides,
        commands=tuple(
            sorted(
                (
                    _command(f"{source}: commands[{i}]", c, duration_s, limits)
                    for i, c in enumerate(commands)
                ),
                key=lambda c: c.at_s,
            )
        ),
        events=tuple(events.pushes),
        attacks=tuple(events.attacks),
        faults=tuple(events.faults),
        leaks=tuple(events.leaks),
        heats=tuple(events.heats),
        signals=tuple(events.signals),
        silences=tuple(events.silences),
        disks=tuple(events.disks),
        world=_world(f"{source}: world", _optional(body, "world", {})),
        config_overrides=dict(overrides),
        link=_link(f"{source}: link", _optional(body, "link", {})),
        zeroed_on_deck=_flag(f"{source}: zeroed_on_deck", body.get("zeroed_on_deck", True)),
        score_from_s=_number(
            f"{source}: score_from_s",
            body.get("score_from_s", 0.0),
            0.0,
            duration_s,
            high_is=" (duration_s)",
        ),
    )


def shipped_scenarios() -> list[str]:
    """Names of the scenarios shipped in hw_sim/scenarios."""
    folder = resources.files("hw_sim") / "scenarios"
    return sorted(
        p.name.removesuffix(".yaml") for p in folder.iterdir() if p.name.endswith(".yaml")
    )


def load_scenario(
    name_or_path: str, config_path: str | os.PathLike[str] = SHIPPED_CONFIG
) -> Scenario:
    """A shipped scenario by name (e.g. 'square') or a YAML file by path, checked against the
    firmware config at config_path (see parse_scenario)."""
    path = Path(name_or_path)
    shipped = shipped_scenarios()
    # A name may hold a dot (depth-change-0.7m): only a .yaml/.yml that is not there is a path.
    if not path.exists() and (name_or_path in shipped or path.suffix not in (".yaml", ".yml")):
        if name_or_path not in shipped:
            raise ScenarioError(
                f"{name_or_path}: no such file or shipped scenario; shipped: {', '.join(shipped)}"
            )
        resource = resources.files("hw_sim") / "scenarios" / f"{name_or_path}.yaml"
        raw, source = resource.read_bytes(), f"{name_or_path}.yaml"
    else:
        try:
            raw, source = path.read_bytes(), str(path)
        except OSError as err:
            raise ScenarioError(f"{path}: cannot read: {err.strerror or err}") from err
    try:
        data = load_yaml(raw, source)
    except ConfigError as err:
        raise ScenarioError(str(err)) from None
    return parse_scenario(data, source, config_path)
