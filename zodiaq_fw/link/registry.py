"""The command registry: every operator command once, and the front ends derived from it.

One Entry per command: its canonical name (the same word at the console and in a scenario's
``cmd:``), the link command it builds, its arguments in order (commands.Field or commands.Choice:
name, unit, limits, help), its help, and how the console's queue treats it (urgent, group,
supersedes, broadcast). From the table come the console's syntax (parse_line, parse_command_line),
the scenario form (command_from_mapping), describe_command, SYNTAX, help_lines and entry_for.

Names and choice words are case-insensitive and '-' and '_' are the same letter (zero-depth =
zero_depth). Field limits are the codec's own objects, so whatever parses fits a frame; the robot's
limits (commands.validate) are checked on top when the caller gives them.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from collections.abc import Set as AbstractSet
from dataclasses import dataclass
from typing import Any, NoReturn

from zodiaq_fw.geometry import N_MOTORS
from zodiaq_fw.link.commands import (
    CALIBRATION,
    CAMERA_ACTION,
    DELTA_DEG,
    DEPTH_M,
    DURATION_S,
    HEADING_DEG,
    MISSION,
    MOTOR,
    MOTOR_STATE,
    THROTTLES,
    URGENT_IDS,
    X_MPS2,
    Y_MPS2,
    AccelCommand,
    CalibrateCommand,
    CameraCommand,
    Choice,
    ClearCommand,
    Command,
    CommandId,
    CommandLimits,
    DepthCommand,
    Field,
    HeadingCommand,
    HoldCommand,
    MissionAbortCommand,
    MissionStartCommand,
    MotorsCommand,
    MotorStateCommand,
    ReportCommand,
    RotateCommand,
    StatusCommand,
    StopCommand,
    SurfaceCommand,
    ZeroDepthCommand,
    validate,
)

__all__ = [
    "ENTRIES",
    "MOTION_GROUPS",
    "SYNTAX",
    "Arg",
    "Command",
    "Entry",
    "command_from_mapping",
    "describe_command",
    "entry_for",
    "field_problem",
    "help_lines",
    "parse_command_line",
    "parse_line",
]

MOTION_GROUPS = frozenset({"mode", "depth", "heading", "planar", "motors", "mission"})
"""Supersession groups of commands that move the robot; a mode change replaces all of them."""


@dataclass(frozen=True)
class Arg:
    """One argument of a command: its frame field or choice, and how the console writes it."""

    spec: Field | Choice
    metavar: str  # the console's placeholder, "M" in "depth M"
    optional: bool = False  # may be left out; the command's attribute is then None
    # The console refuses 0 as well (a zero duration means nothing); a scenario may still send
    # it with beyond_limits to see the robot's NAK.
    positive: bool = False
    per_motor: bool = False  # a value per motor: N=T pairs at the console, {N: T} in a scenario
    fmt: str = "g"  # describe_command's format of the value ("+g": a turn shows its sign)
    prefix: str = ""  # describe_command's word before the value: "... m/s^2 for 5 s"

    @property
    def name(self) -> str:
        """The command's attribute and the scenario key (unit in the name: depth_m)."""
        return self.spec.name

    @property
    def unit(self) -> str:
        return self.spec.unit if isinstance(self.spec, Field) else ""

    @property
    def help(self) -> str:
        return self.spec.help


@dataclass(frozen=True)
class Entry:
    """One command as the operator knows it."""

    name: str  # canonical, words joined by '-'
    cls: type[Command]
    help: str
    args: tuple[Arg, ...] = ()
    group: str | None = None  # supersession key (MOTION_GROUPS), None: never replaced
    aliases: tuple[str, ...] = ()  # other console spellings of several words: "mission abort"
    broadcast: bool = False  # one Nanomodem broadcast to every robot holding the key, no reply

    @property
    def command_id(self) -> CommandId:
        return self.cls.ID

    @property
    def urgent(self) -> bool:
        """Jumps the console's queue and preempts a command being retried (URGENT_IDS)."""
        return self.cls.ID in URGENT_IDS

    @property
    def supersedes(self) -> frozenset[str]:
        """Groups whose older commands not yet done this one replaces.

        A mode change (stop, surface, hold) ends every motion; any other command its own group.
        """
        if self.group == "mode":
            return MOTION_GROUPS
        return frozenset() if self.group is None else frozenset({self.group})

    @property
    def said(self) -> str:
        """The words describe_command starts with: the first alias, else the name."""
        return self.aliases[0] if self.aliases else self.name


ENTRIES: tuple[Entry, ...] = (
    Entry("status", StatusCommand, "ask for a reply (every reply carries the status)"),
    Entry("hold", HoldCommand, "hold the depth and heading measured now", group="mode"),
    Entry("depth", DepthCommand, "hold a depth", (Arg(DEPTH_M, "M"),), group="depth"),
    Entry("heading", HeadingCommand, "hold a heading", (Arg(HEADING_DEG, "DEG"),), group="heading"),
    Entry(
        "rotate",
        RotateCommand,
        "turn by an angle from the heading held (more than one turn allowed)",
        (Arg(DELTA_DEG, "DEG", fmt="+g"),),
        group="heading",
    ),
    Entry(
        "accel",
        AccelCommand,
        "open-loop planar acceleration in the mission frame",
        (
            Arg(X_MPS2, "X"),
            Arg(Y_MPS2, "Y"),
            Arg(DURATION_S, "SECONDS", optional=True, positive=True, prefix="for"),
        ),
        group="planar",
    ),
    Entry("stop", StopCommand, "motors off (IDLE)", group="mode"),
    Entry("surface", SurfaceCommand, "climb to the surface (depth control only)", group="mode"),
    Entry(
        "motors",
        MotorsCommand,
        "direct throttles; motors not named are stopped",
        (Arg(THROTTLES, "N=T", per_motor=True),),
        group="motors",
    ),
    Entry(
        "mission",
        MissionStartCommand,
        "start a built-in mission",
        (Arg(MISSION, "NAME"),),
        group="mission",
        aliases=("mission start",),
    ),
    Entry(
        "mission-abort",
        MissionAbortCommand,
        "abort the running mission",
        aliases=("mission abort",),
    ),
    Entry(
        "zero-depth",
        ZeroDepthCommand,
        "take the present pressure as depth 0 (at the surface only)",
    ),
    Entry("camera", CameraCommand, "record video or take a still", (Arg(CAMERA_ACTION, "ACTION"),)),
    Entry("clear", ClearCommand, "unlatch the failsafes whose cause is gone"),
    Entry(
        "calibrate",
        CalibrateCommand,
        "calibrate a sensor by moving the robot (from HOLD at depth)",
        (Arg(CALIBRATION, "WHAT"),),
        group="mission",
    ),
    Entry(
        "motor-state",
        MotorStateCommand,
        "declare a motor failed (left out of the allocation, kept across restarts) or ok again",
        (Arg(MOTOR, "N"), Arg(MOTOR_STATE, "STATE")),
        aliases=("motor",),
    ),
    Entry(
        "report",
        ReportCommand,
        "ask for the motors' state: failed, the last self-test's verdicts, shares, suspect",
    ),
    Entry(
        "emergency",
        SurfaceCommand,
        "surface every robot holding the key: one Nanomodem broadcast, no reply guaranteed",
        group="mode",
        broadcast=True,
    ),
)


def _key(word: str) -> str:
    return word.lower().replace("_", "-")


_BY_NAME = {e.name: e for e in ENTRIES}
_BY_ALIAS = {tuple(_key(w) for w in a.split()): e for e in ENTRIES for a in e.aliases}
_BY_ID = {e.command_id: e for e in ENTRIES if not e.broadcast}
_BROADCAST_BY_ID = {e.command_id: e for e in ENTRIES if e.broadcast}
_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")


def entry_for(cmd: Command, broadcast: bool = False) -> Entry:
    """The entry of cmd's command id (its broadcast form if broadcast); ValueError if none."""
    entry = (_BROADCAST_BY_ID if broadcast else _BY_ID).get(cmd.ID)
    if entry is None:
        raise ValueError(f"{cmd.ID.name} has no {'broadcast ' if broadcast else ''}form")
    return entry


# --- syntax and help ------------------------------------------------------------------------------


def _usage(said: str, entry: Entry) -> str:
    words = [said]
    for arg in entry.args:
        if arg.per_motor:
            words.append(f"{arg.metavar} [{arg.metavar} ...]")
        else:
            words.append(f"[{arg.metavar}]" if arg.optional else arg.metavar)
    return " ".join(words)


def _note(arg: Arg) -> str:
    """An argument's limits, unit and meaning, e.g. "M: 0..65.535 m, positive down"."""
    spec = arg.spec
    if isinstance(spec, Choice):
        return f"{arg.metavar}: {'|'.join(spec.words)}, {spec.help}"
    if spec.wraps:
        period = (spec.raw_hi + 1) / spec.scale
        return f"{arg.metavar}: any {spec.unit} taken modulo {period:g}, {spec.help}"
    span = f"{spec.lo:g}..{spec.with_unit(spec.hi)}"
    if arg.positive:
        span = f"{spec.lo:g} < {arg.metavar} <= {spec.with_unit(spec.hi)}"
    if arg.per_motor:
        return f"N: motor 1..{N_MOTORS} or all (the rest); T: {span}, {spec.help}"
    return f"{arg.metavar}: {span}, {spec.help}"


def _syntax(entry: Entry) -> str:
    notes = [_note(arg) for arg in entry.args]
    notes += [f"also: {_usage(alias, entry)}" for alias in entry.aliases]
    usage = _usage(entry.name, entry)
    return f"{usage}  ({'; '.join(notes)})" if notes else usage


SYNTAX = {e.name: _syntax(e) for e in ENTRIES}
"""Operator syntax of every command with units and limits, keyed by its canonical name."""


def help_lines() -> list[str]:
    """The console's help: each command's syntax, then what it does."""
    lines = []
    for entry in ENTRIES:
        lines.append(SYNTAX[entry.name])
        lines.append(f"    {entry.help}{'; urgent: jumps the queue' if entry.urgent else ''}")
    lines.append(
        "words are case-insensitive, '-' and '_' the same (zero-depth = zero_depth); "
        "units after a value may be typed (depth 1.5 m)"
    )
    return lines


def describe_command(cmd: Command) -> str:
    """cmd in operator syntax with units, e.g. "depth 1.5 m", "motors 6=-0.5 10=0.5"."""
    entry = entry_for(cmd)
    given = [(arg, v) for arg in entry.args if (v := getattr(cmd, arg.name)) is not None]
    words = [entry.said]
    for i, (arg, value) in enumerate(given):
        if arg.per_motor:
            pairs = [f"{m}={t:g}" for m, t in enumerate(value, start=1) if t != 0.0]
            words.append(" ".join(pairs) if pairs else "all=0")
        elif isinstance(arg.spec, Choice):
            words.append(arg.spec.enum(value).name.lower())
        else:
            words += [arg.prefix] if arg.prefix else []
            words.append(format(value, arg.fmt))
            # One unit for a run of values that share it: "accel 0.1 -0.2 m/s^2".
            next_unit = given[i + 1][0].unit if i + 1 < len(given) else None
            words += [arg.unit] if arg.unit and arg.unit != next_unit else []
    return " ".join(words)


# --- the console ----------------------------------------------------------------------------------


def _fail(said: str, entry: Entry, problem: str) -> NoReturn:
    raise ValueError(f"{said}: {problem}; syntax: {SYNTAX[entry.name]}")


def _resolve(words: list[str]) -> tuple[str, Entry, list[str]]:
    """(the words that named the command, its entry, the words after them)."""
    for alias, aliased in _BY_ALIAS.items():
        if tuple(_key(w) for w in words[: len(alias)]) == alias:
            return " ".join(alias), aliased, words[len(alias) :]
    entry = _BY_NAME.get(_key(words[0]))
    if entry is None:
        raise ValueError(f"unknown command {words[0]!r}; commands: {', '.join(SYNTAX)} (type help)")
    return entry.name, entry, words[1:]


def _number(said: str, entry: Entry, token: str, what: str) -> float:
    if _NUMBER.fullmatch(token) is None:
        _fail(said, entry, f"{what} {token!r} is not a number")
    value = float(token)
    if not math.isfinite(value):
        _fail(said, entry, f"{what} {token!r} is not a finite number")
    return value


def _throttles(said: str, entry: Entry, arg: Arg, words: list[str]) -> tuple[float, ...]:
    """N=T pairs; N = all sets every motor not named (describe_command's "motors all=0")."""
    assert isinstance(arg.spec, Field)
    if not words:
        _fail(said, entry, f"want at least one {arg.metavar}")
    throttle_by_motor: dict[int | str, float] = {}
    for word in words:
        number, sep, throttle = word.partition("=")
        if not sep or not (number.isdigit() or number == "all"):
            _fail(said, entry, f"{word!r} is not {arg.metavar}")
        motor = number if number == "all" else int(number)
        if isinstance(motor, int) and not 1 <= motor <= N_MOTORS:
            _fail(said, entry, f"motor {motor} not in 1..{N_MOTORS}")
        if motor in throttle_by_motor:
            _fail(said, entry, f"motor {motor} given twice")
        what = f"M{motor} throttle" if isinstance(motor, int) else "all throttle"
        value = _number(said, entry, throttle, what)
        if (problem := arg.spec.problem(value)) is not None:
            _fail(said, entry, f"{what} {problem}")
        throttle_by_motor[motor] = value
    rest = throttle_by_motor.get("all", 0.0)
    return tuple(throttle_by_motor.get(m, rest) for m in range(1, N_MOTORS + 1))


def _console_value(said: str, entry: Entry, arg: Arg, word: str) -> Any:
    spec = arg.spec
    if isinstance(spec, Choice):
        member = next((m for m in spec.enum if _key(m.name) == _key(word)), None)
        if member is None:
            _fail(said, entry, f"unknown {spec.name} {word!r}; allowed: {', '.join(spec.words)}")
        return member
    value = _number(said, entry, word, arg.metavar)
    if arg.positive and value <= 0.0:
        _fail(said, entry, f"{arg.metavar} {value:g} must be above 0")
    if (problem := spec.problem(value)) is not None:
        _fail(said, entry, f"{arg.metavar} {problem}")
    return value


def _console_args(said: str, entry: Entry, words: list[str]) -> dict[str, Any]:
    if entry.args and entry.args[0].per_motor:
        return {entry.args[0].name: _throttles(said, entry, entry.args[0], words)}
    # The units and 'for' that describe_command writes after a value, so its output parses back.
    noise = {a.unit for a in entry.args if a.unit} | {a.prefix for a in entry.args if a.prefix}
    words = [w for i, w in enumerate(words) if i == 0 or w not in noise]
    lo, hi = sum(not a.optional for a in entry.args), len(entry.args)
    if not lo <= len(words) <= hi:
        want = f"{lo}" if lo == hi else f"{lo} to {hi}"
        _fail(said, entry, f"want {want} argument{'' if hi == 1 else 's'}, got {len(words)}")
    return {a.name: _console_value(said, entry, a, w) for a, w in zip(entry.args, words)}


def _limit_text(cmd: Command, limits: CommandLimits) -> str:
    """The robot limit that an OUT_OF_RANGE from validate() refers to, in operator words."""
    match cmd:
        case DepthCommand():
            return f"depth 0..{limits.max_depth_m:g} m"
        case RotateCommand():
            return f"rotation within +-{limits.max_rotate_deg:g} deg"
        case AccelCommand():
            return (
                f"|(X, Y)| <= {limits.max_accel_mps2:g} m/s^2, "
                f"SECONDS <= {limits.max_duration_s:g} s"
            )
        case MotorsCommand():
            return f"|throttle| <= {limits.cap:g}"
    return "the robot's limits"


def parse_line(text: str, limits: CommandLimits | None = None) -> tuple[Entry, Command]:
    """The entry and link command of one line of operator syntax (SYNTAX); ValueError, one line.

    With limits, values the robot would refuse as OUT_OF_RANGE are refused here
    (commands.validate), so the operator hears it at once, not after a round trip.
    """
    words = text.lower().split()
    if not words:
        raise ValueError(f"empty command; commands: {', '.join(SYNTAX)} (type help)")
    said, entry, rest = _resolve(words)
    cmd = entry.cls(**_console_args(said, entry, rest))
    if limits is not None and (reason := validate(cmd, limits)) is not None:
        raise ValueError(
            f"{describe_command(cmd)}: beyond the robot's limits ({reason.name}); "
            f"want {_limit_text(cmd, limits)}"
        )
    return entry, cmd


def parse_command_line(text: str, limits: CommandLimits | None = None) -> Command:
    """parse_line without the entry."""
    return parse_line(text, limits)[1]


# --- the scenario form ----------------------------------------------------------------------------


def _shown(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:76] + " ..."


def _mapped_number(where: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{where}: expected a number, got {_shown(value)}")
    try:
        number = float(value)
    except OverflowError:  # an integer beyond any float
        number = math.inf
    if not math.isfinite(number):
        raise ValueError(f"{where}: expected a number, got {_shown(value)}")
    return number


def _mapped_value(where: str, arg: Arg, value: Any) -> Any:
    spec = arg.spec
    if isinstance(spec, Choice):
        member = next(
            (m for m in spec.enum if isinstance(value, str) and _key(m.name) == _key(value)), None
        )
        if member is None:
            allowed = ", ".join(spec.words)
            raise ValueError(f"{where}: unknown {spec.name} {_shown(value)}; allowed: {allowed}")
        return member
    if not arg.per_motor:
        return _mapped_number(where, value)
    if not isinstance(value, Mapping) or not value:
        raise ValueError(f"{where}: expected motor: throttle pairs, got {_shown(value)}")
    for motor in value:
        if isinstance(motor, bool) or not isinstance(motor, int) or not 1 <= motor <= N_MOTORS:
            raise ValueError(f"{where}.{motor}: motor must be 1..{N_MOTORS}")
    throttles = {m: _mapped_number(f"{where}.{m}", t) for m, t in value.items()}
    return tuple(throttles.get(m, 0.0) for m in range(1, N_MOTORS + 1))


def command_from_mapping(
    where: str, raw: Any, extra_keys: AbstractSet[str] = frozenset()
) -> tuple[Entry, Command]:
    """The entry and command of a mapping {cmd: NAME, <argument key>: value, ...}.

    ValueError "<where>.<key>: problem" for a bad key or value; extra_keys are the caller's own
    keys (allowed, not read). Values are only checked to be numbers or choices here: the frame's
    limits are field_problem()'s, so the caller may check the robot's limits first.
    """
    if not isinstance(raw, Mapping) or "cmd" not in raw:
        raise ValueError(f"{where}: expected a mapping with 'cmd', got {_shown(raw)}")
    name = raw["cmd"]
    entry = _BY_NAME.get(_key(name)) if isinstance(name, str) else None
    if entry is None:
        allowed = ", ".join(_BY_NAME)
        raise ValueError(f"{where}.cmd: unknown command {_shown(name)}; allowed: {allowed}")
    keys = {"cmd", *(a.name for a in entry.args), *extra_keys}
    unknown = sorted(str(k) for k in raw if k not in keys)
    if unknown:
        raise ValueError(f"{where}.{unknown[0]}: unknown key; allowed: {', '.join(sorted(keys))}")
    missing = [a.name for a in entry.args if not a.optional and a.name not in raw]
    if missing:
        raise ValueError(f"{where}.{missing[0]}: missing key")
    values = {
        a.name: _mapped_value(f"{where}.{a.name}", a, raw[a.name])
        for a in entry.args
        if a.name in raw
    }
    return entry, entry.cls(**values)


def field_problem(cmd: Command) -> tuple[str, str] | None:
    """(key, problem) of the first argument no frame can carry, e.g. ("depth_m", "70 m outside
    0..65.535 m") or ("throttles.6", ...); None when every one fits."""
    for arg in entry_for(cmd).args:
        spec, value = arg.spec, getattr(cmd, arg.name)
        if not isinstance(spec, Field) or value is None:
            continue
        pairs = enumerate(value, start=1) if arg.per_motor else [(None, value)]
        for motor, number in pairs:
            if (problem := spec.problem(number)) is not None:
                return (arg.name if motor is None else f"{arg.name}.{motor}"), problem
    return None
