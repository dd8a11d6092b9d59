"""The command registry (link/registry.py): one table, the same commands and limits everywhere."""

from __future__ import annotations

from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st

from hw_sim.scenario import ScenarioError, TimedCommand, parse_scenario
from zodiaq_fw.geometry import N_MOTORS
from zodiaq_fw.link.commands import (
    CommandLimits,
    Field,
    HoldCommand,
    StatusCommand,
    SurfaceCommand,
    validate,
)
from zodiaq_fw.link.registry import (
    ENTRIES,
    MOTION_GROUPS,
    SYNTAX,
    Arg,
    Command,
    Entry,
    command_from_mapping,
    describe_command,
    entry_for,
    field_problem,
    help_lines,
    parse_line,
)

LIMITS = CommandLimits(max_depth_m=2.5, cap=0.8, max_accel_mps2=0.1)

# One console line per entry; a new entry without one fails test_every_entry_has_a_sample.
SAMPLES = {
    "status": "status",
    "hold": "hold",
    "depth": "depth 1.5",
    "heading": "heading 270.25",
    "rotate": "rotate -90",
    "accel": "accel 0.006 -0.003 40",
    "stop": "stop",
    "surface": "surface",
    "motors": "motors 6=-0.5 8=-0.5 10=0.5 12=0.5",
    "mission": "mission start descend_scan",
    "mission-abort": "mission abort",
    "zero-depth": "zero-depth",
    "camera": "camera still",
    "clear": "clear",
    "calibrate": "calibrate compass",
    "motor-state": "motor 5 failed",
    "report": "report",
    "emergency": "emergency",
}


def mapping_of(entry: Entry, cmd: Command) -> dict[str, Any]:
    """cmd in the scenario form, written from the entry's arguments."""
    out: dict[str, Any] = {"cmd": entry.name}
    for arg in entry.args:
        value = getattr(cmd, arg.name)
        if value is None:
            continue
        if arg.per_motor:
            # A scenario names at least one motor: all stopped is {1: 0}.
            out[arg.name] = {m: t for m, t in enumerate(value, start=1) if t != 0.0} or {1: 0.0}
        elif isinstance(arg.spec, Field):
            out[arg.name] = value
        else:
            out[arg.name] = value.name.lower()
    return out


def command_with(entry: Entry, arg: Arg, value: float) -> Command:
    """A command of entry with arg at value (the first motor for throttles), others harmless."""
    kwargs: dict[str, Any] = {}
    for a in entry.args:
        if isinstance(a.spec, Field):
            kwargs[a.name] = None if a.optional else 0.0
            if a.per_motor:
                kwargs[a.name] = (0.0,) * N_MOTORS
        else:
            kwargs[a.name] = next(iter(a.spec.enum))
    kwargs[arg.name] = (value,) + (0.0,) * (N_MOTORS - 1) if arg.per_motor else value
    return entry.cls(**kwargs)


def load(entry: Entry, cmd: Command) -> TimedCommand:
    """cmd through the scenario loader (shipped config), beyond_limits where the robot refuses."""
    fields = mapping_of(entry, cmd) | {"at_s": 0}
    if validate(cmd, LIMITS) is not None:
        fields["beyond_limits"] = True
    data = {"name": "t", "duration_s": 10, "commands": [fields]}
    return parse_scenario(data, "s.yaml").commands[0]


def test_every_entry_has_a_sample() -> None:
    assert list(SAMPLES) == [e.name for e in ENTRIES] == list(SYNTAX)


@pytest.mark.parametrize("entry", ENTRIES, ids=[e.name for e in ENTRIES])
def test_every_entry_round_trips(entry: Entry) -> None:
    got_entry, cmd = parse_line(SAMPLES[entry.name], LIMITS)
    assert got_entry is entry, f"want {entry.name}, got {got_entry.name}"
    text = describe_command(cmd)
    assert parse_line(text, LIMITS)[1] == cmd, f"{text!r} does not parse back to {cmd}"
    assert command_from_mapping("c", mapping_of(entry, cmd)) == (entry, cmd)
    assert entry_for(cmd, broadcast=entry.broadcast) is entry
    cmd.encode_args()  # fits a frame, else ValueError


def _grid(spec: Field) -> st.SearchStrategy[float]:
    # Values describe_command writes exactly (%g keeps 6 digits; 1/127 does not fit them).
    if spec.scale % 10 and spec.scale != 1:
        return st.integers(-100, 100).map(lambda r: r / 100)
    return st.integers(spec.raw_lo, spec.raw_hi).map(lambda r: r / spec.scale)


def _any_command(entry: Entry) -> st.SearchStrategy[Command]:
    parts: dict[str, st.SearchStrategy[Any]] = {}
    for arg in entry.args:
        spec = arg.spec
        if not isinstance(spec, Field):
            parts[arg.name] = st.sampled_from(list(spec.enum))
        elif arg.per_motor:
            parts[arg.name] = st.tuples(*[_grid(spec)] * N_MOTORS)
        else:
            value = _grid(spec).filter(lambda v: v > 0.0) if arg.positive else _grid(spec)
            parts[arg.name] = st.none() | value if arg.optional else value
    return st.fixed_dictionaries(parts).map(lambda kwargs: entry.cls(**kwargs))


@given(st.sampled_from(ENTRIES).flatmap(lambda e: st.tuples(st.just(e), _any_command(e))))
def test_any_command_round_trips_through_both_front_ends(pair: tuple[Entry, Command]) -> None:
    entry, cmd = pair
    text = describe_command(cmd)
    assert parse_line(text) == (entry_for(cmd), cmd), f"{text!r} -> {parse_line(text)}"
    assert command_from_mapping("c", mapping_of(entry, cmd))[1] == cmd
    assert field_problem(cmd) is None
    cmd.encode_args()


@pytest.mark.parametrize("entry", ENTRIES, ids=[e.name for e in ENTRIES])
def test_the_same_name_works_in_both_front_ends(entry: Entry) -> None:
    args = SAMPLES[entry.name].split()[len(entry.said.split()) :]
    want = parse_line(SAMPLES[entry.name])
    mapping = mapping_of(entry, want[1])
    for name in {entry.name, entry.name.replace("-", "_"), entry.name.upper()}:
        got = parse_line(" ".join([name, *args]))
        assert got == want, f"console {name!r}: want {want}, got {got}"
        assert command_from_mapping("c", mapping | {"cmd": name}) == want, f"mapping {name!r}"


def test_aliases_and_names_of_the_old_front_ends() -> None:
    cases = {
        "mission start square": "mission square",
        "mission abort": "mission-abort",
        "mission_abort": "mission abort",
        "zero_depth": "zero-depth",
        "Mission Start Descend-Scan": "mission descend_scan",
    }
    for text, same in cases.items():
        assert parse_line(text) == parse_line(same), f"{text!r} != {same!r}"


def _fields() -> list[tuple[Entry, Arg]]:
    return [(e, a) for e in ENTRIES for a in e.args if isinstance(a.spec, Field)]


@pytest.mark.parametrize(
    ("entry", "arg"), _fields(), ids=[f"{e.name}-{a.name}" for e, a in _fields()]
)
def test_field_limits_are_the_codecs_in_every_front_end(entry: Entry, arg: Arg) -> None:
    spec = arg.spec
    assert isinstance(spec, Field)
    step = 1 / spec.scale
    if spec.wraps:
        far = command_with(entry, arg, 1e6)
        assert parse_line(describe_command(far))[1] == far and load(entry, far).command == far
        far.encode_args()
        return
    for limit in (spec.lo, spec.hi):
        cmd = command_with(entry, arg, limit)
        cmd.encode_args()
        assert load(entry, cmd).command == cmd, f"{arg.name} at {limit:g}: want loaded"
        if not (arg.positive and limit <= 0.0):
            assert parse_line(describe_command(cmd))[1] == cmd, f"{arg.name} at {limit:g}"
    for beyond in (spec.lo - step, spec.hi + step):
        cmd = command_with(entry, arg, beyond)
        text = describe_command(cmd)
        with pytest.raises(ValueError, match=r"outside|must be above") as console:
            parse_line(text)
        assert "\n" not in str(console.value), str(console.value)
        with pytest.raises(ScenarioError, match=r"cannot be sent in a command frame: .*outside"):
            load(entry, cmd)
        with pytest.raises(ValueError, match=r"outside"):
            cmd.encode_args()


def test_help_lists_every_command_with_units_and_limits() -> None:
    lines = help_lines()
    for entry in ENTRIES:
        syntax = SYNTAX[entry.name]
        at = lines.index(syntax)
        assert entry.help in lines[at + 1], f"{entry.name}: want its help after {syntax!r}"
        for arg in entry.args:
            spec = arg.spec
            if not isinstance(spec, Field):
                assert "|".join(spec.words) in syntax, f"{entry.name}: want {spec.words}"
                continue
            want = [spec.unit] if spec.wraps else [f"{spec.lo:g}", spec.with_unit(spec.hi)]
            for part in want:
                assert part in syntax, f"{entry.name}: want {part!r} in {syntax!r}"
        for alias in entry.aliases:
            assert alias in syntax, f"{entry.name}: want the alias {alias!r} in {syntax!r}"


def test_queue_metadata() -> None:
    urgent = {e.name for e in ENTRIES if e.urgent}
    assert urgent == {"stop", "surface", "hold", "clear", "mission-abort", "emergency"}, urgent
    groups = {e.name: e.group for e in ENTRIES}
    want = {
        "stop": "mode",
        "surface": "mode",
        "hold": "mode",
        "emergency": "mode",
        "depth": "depth",
        "heading": "heading",
        "rotate": "heading",
        "accel": "planar",
        "motors": "motors",
        "mission": "mission",
        "calibrate": "mission",  # a calibration turn is a mission: a newer one replaces it
    }
    assert groups == want | {n: None for n in groups if n not in want}, groups
    assert MOTION_GROUPS == {"mode", "depth", "heading", "planar", "motors", "mission"}
    for entry in ENTRIES:
        want_sup = MOTION_GROUPS if entry.group == "mode" else {entry.group} - {None}
        assert entry.supersedes == want_sup, f"{entry.name}: {entry.supersedes}"


def test_emergency_is_the_only_broadcast_and_surfaces() -> None:
    assert [e.name for e in ENTRIES if e.broadcast] == ["emergency"]
    entry, cmd = parse_line("emergency")
    assert entry.broadcast and cmd == SurfaceCommand()
    assert "no reply" in entry.help
    assert entry_for(SurfaceCommand()).name == "surface"
    assert entry_for(SurfaceCommand(), broadcast=True) is entry
    with pytest.raises(ValueError, match="HOLD has no broadcast form"):
        entry_for(HoldCommand(), broadcast=True)


def test_limits_refuse_what_the_robot_would() -> None:
    with pytest.raises(ValueError, match=r"^depth 3 m: beyond the robot's limits \(OUT_OF_RANGE"):
        parse_line("depth 3", LIMITS)
    assert parse_line("depth 3")[1] == command_with(ENTRIES[2], ENTRIES[2].args[0], 3.0)
    assert parse_line("status", LIMITS)[1] == StatusCommand()


@pytest.mark.parametrize(
    ("code", "lo", "hi"), [("b", -129, 0), ("B", 0, 256), ("h", 1, 5), ("H", -1, 3)]
)
def test_a_field_that_its_wire_type_cannot_hold_is_refused(code: str, lo: int, hi: int) -> None:
    with pytest.raises(ValueError, match="Field x"):
        Field("x", "", 1, code, lo, hi, "")
