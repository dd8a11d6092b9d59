"""Scenario files (hw_sim.scenario): every key checked at load time, one line per problem."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import example, given, settings
from hypothesis import strategies as st

from hw_sim.camera import Coral
from hw_sim.scenario import (
    MAX_RETRIES,
    Scenario,
    ScenarioError,
    TimedCommand,
    TimedDisk,
    TimedFault,
    TimedHeat,
    TimedLeak,
    TimedSignal,
    TimedSilence,
    WorldParams,
    load_scenario,
    parse_scenario,
    shipped_scenarios,
)
from zodiaq_fw.errors import ConfigError
from zodiaq_fw.link.commands import (
    AccelCommand,
    CameraAction,
    CameraCommand,
    ClearCommand,
    Command,
    DepthCommand,
    HeadingCommand,
    HoldCommand,
    MissionAbortCommand,
    MissionId,
    MissionStartCommand,
    MotorsCommand,
    RotateCommand,
    StatusCommand,
    StopCommand,
    SurfaceCommand,
    ZeroDepthCommand,
)

SOURCE = "s.yaml"


def scenario(**extra: Any) -> dict[str, Any]:
    return {"name": "t", "duration_s": 100, "commands": [], **extra}


def command(**fields: Any) -> dict[str, Any]:
    return scenario(commands=[{"at_s": 0, **fields}])


def event(**fields: Any) -> dict[str, Any]:
    return scenario(events=[{"at_s": 10, **fields}])


def error_of(data: object) -> str:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(data, SOURCE)
    message = str(info.value)
    assert "\n" not in message, f"want one line, got {message!r}"
    return message


def load_text(tmp_path: Path, text: str) -> Scenario:
    path = tmp_path / "s.yaml"
    path.write_text(text, encoding="utf-8")
    return load_scenario(str(path))


@pytest.mark.parametrize("name", shipped_scenarios())
def test_every_shipped_scenario_loads(name: str) -> None:
    scn = load_scenario(name)
    assert scn.name == name and scn.commands is not None


# ------------------------------------------------------------------------------------ new events
def test_new_events_become_their_dataclasses() -> None:
    scn = parse_scenario(
        scenario(
            events=[
                {"at_s": 5, "fault": {"device": "ms5837", "kind": "stuck", "duration_s": 4}},
                {"at_s": 6, "leak": {"rh_pct_per_min": 2}},
                {"at_s": 7, "heat": {"c_per_min": 1.5}},
                {"at_s": 8, "signal": "KILL"},
                {"at_s": 9, "link_silence_s": 30},
                {"at_s": 10, "push_n": [0, 0, -0.5], "duration_s": 3},
                {"at_s": 11, "attack": "forge", "count": 2},
            ]
        ),
        SOURCE,
    )
    assert scn.faults == (TimedFault(5.0, "ms5837", "stuck", 4.0),)
    assert scn.leaks == (TimedLeak(6.0, 2.0),)
    assert scn.heats == (TimedHeat(7.0, 1.5),)
    assert scn.signals == (TimedSignal(8.0, "KILL"),)
    assert scn.silences == (TimedSilence(9.0, 30.0),)
    assert len(scn.events) == 1 and scn.events[0].force_n == (0.0, 0.0, -0.5)
    assert len(scn.attacks) == 1 and scn.attacks[0].count == 2


def test_a_scenario_without_new_keys_has_empty_ones() -> None:
    scn = parse_scenario(scenario(), SOURCE)
    assert (scn.faults, scn.leaks, scn.heats, scn.signals, scn.silences) == ((),) * 5
    assert scn.config_overrides == {}


def test_clear_command() -> None:
    scn = parse_scenario(command(cmd="clear"), SOURCE)
    assert scn.commands[0].command == ClearCommand()


BAD = [
    # (id, scenario data, start of the message after "s.yaml: ")
    (
        "fault-device",
        event(fault={"device": "ms5838", "kind": "nack", "duration_s": 1}),
        "events[0].fault.device: unknown device 'ms5838'; allowed: ms5837, bno055, sht31, "
        "hat0, hat1, hat2, modem",
    ),
    (
        "fault-kind",
        event(fault={"device": "hat1", "kind": "smoke", "duration_s": 1}),
        "events[0].fault.kind: unknown fault kind 'smoke'; allowed: nack, stuck, garbage, gone, "
        "reset",
    ),
    (
        "fault-no-duration",
        event(fault={"device": "hat1", "kind": "gone"}),
        "events[0].fault.duration_s: missing key",
    ),
    (
        "fault-zero-duration",
        event(fault={"device": "hat1", "kind": "gone", "duration_s": 0}),
        "events[0].fault.duration_s: must be > 0, got 0",
    ),
    (
        "fault-extra-key",
        event(fault={"device": "hat1", "kind": "gone", "duration_s": 1}, duration_s=1),
        "events[0].duration_s: unknown key; allowed: at_s, fault",
    ),
    ("leak-zero", event(leak={"rh_pct_per_min": 0}), "events[0].leak.rh_pct_per_min: must be > 0"),
    ("leak-scalar", event(leak=2), "events[0].leak: expected a mapping, got 2"),
    ("heat-absurd", event(heat={"c_per_min": 1e300}), "events[0].heat.c_per_min: must be <= 100"),
    ("heat-string", event(heat={"c_per_min": "1"}), "events[0].heat.c_per_min: expected a number"),
    (
        "signal",
        event(signal="STOP"),
        "events[0].signal: unknown signal 'STOP'; allowed: TERM, INT, HUP, QUIT, KILL",
    ),
    ("silence-zero", event(link_silence_s=0), "events[0].link_silence_s: must be > 0, got 0"),
    (
        "silence-long",
        event(link_silence_s=101),
        "events[0].link_silence_s: must be <= 100 (duration_s), got 101",
    ),
    (
        "two-kinds",
        event(signal="TERM", link_silence_s=5),
        "events[0]: give exactly one of push_n, twist_nm, attack, fault, leak, heat, signal, "
        "link_silence_s",
    ),
    ("no-kind", event(), "events[0]: give exactly one of"),
    ("event-scalar", scenario(events=[3]), "events[0]: give exactly one of"),
    # at_s beyond the end is refused, not silently never sent
    (
        "command-late",
        command(at_s=101, cmd="hold"),
        "commands[0].at_s: must be <= 100 (duration_s)",
    ),
    ("signal-late", event(at_s=150, signal="INT"), "events[0].at_s: must be <= 100 (duration_s)"),
    (
        "attack-late",
        event(at_s=150, attack="replay", count=1),
        "events[0].at_s: must be <= 100 (duration_s)",
    ),
    (
        "push-late",
        event(at_s=150, push_n=[0, 0, 1], duration_s=1),
        "events[0].at_s: must be <= 100 (duration_s)",
    ),
    ("score-late", scenario(score_from_s=101), "score_from_s: must be <= 100 (duration_s)"),
    # names: a run writes <log-dir>/<name>-seed<N>
    ("name-path", scenario(name="../../x"), "name: expected a plain file name"),
    ("name-slash", scenario(name="a/b"), "name: expected a plain file name"),
    ("name-dot", scenario(name=".x"), "name: expected a plain file name"),
    ("name-long", scenario(name="a" * 65), "name: expected a plain file name"),
    ("name-int", scenario(name=12), "name: expected a plain file name"),
    # commands the robot would refuse for their values
    (
        "throttle",
        command(cmd="motors", throttles={6: 1.5}),
        "commands[0].throttles.6: 1.5 is beyond the robot's limits (it would answer NAK "
        "OUT_OF_RANGE); allowed: -0.8..0.8 (motors.cap)",
    ),
    (
        "rotate",
        command(cmd="rotate", delta_deg=1e9),
        "commands[0].delta_deg: 1e+09 is beyond the robot's limits (it would answer NAK "
        "OUT_OF_RANGE); allowed: -720..720 deg",
    ),
    (
        "depth",
        command(cmd="depth", depth_m=3.0),
        "commands[0].depth_m: 3 is beyond the robot's limits (it would answer NAK "
        "OUT_OF_RANGE); allowed: 0..2.5 m (safety.max_depth_m)",
    ),
    (
        "accel",
        command(cmd="accel", x_mps2=0.3, y_mps2=0.0),
        "commands[0].x_mps2: (0.3, 0) is beyond the robot's limits",
    ),
    (
        "accel-duration",
        command(cmd="accel", x_mps2=0.006, y_mps2=0.0, duration_s=601),
        "commands[0].duration_s: 601 is beyond the robot's limits",
    ),
    (
        "not-beyond",
        command(cmd="depth", depth_m=1.0, beyond_limits=True),
        "commands[0].beyond_limits: the command is within the robot's limits",
    ),
    ("cmd-list", command(cmd=["hold"]), "commands[0].cmd: unknown command ['hold']"),
    # the config: block is checked exactly like the firmware config
    (
        "config-range",
        scenario(config={"safety": {"endurance_s": 1e9}}),
        "config.safety.endurance_s: out of range: got 1000000000.0; allowed: 10 <= endurance_s",
    ),
    (
        "config-unknown",
        scenario(config={"safety": {"endurnce_s": 90}}),
        "config.safety.endurnce_s: unknown key",
    ),
    (
        "config-cross",
        scenario(config={"safety": {"endurance_s": 9000}}),
        "config.safety.endurance_hard_s: not longer than safety.endurance_s",
    ),
    ("config-scalar", scenario(config=5), "config: expected a mapping, got 5"),
    ("seed-negative", scenario(seed=-1), "seed: expected a whole number 0..4294967295, got -1"),
    ("duration-absurd", scenario(duration_s=1e300), "duration_s: must be <= 86400"),
    ("plant-scalar", scenario(plant=5), "plant: expected a mapping, got 5"),
    (
        "retries",
        scenario(link={"retries": 10**6}),
        f"link.retries: expected a whole number 0..{MAX_RETRIES}",
    ),
    (
        "long-value",
        command(cmd="x" * 500),
        "commands[0].cmd: unknown command '" + "x" * 75 + " ...",
    ),
    ("world-key", scenario(world={"corals": []}), "world.corals: unknown key; allowed: camera,"),
    (
        "coral-missing-r",
        scenario(world={"coral": [{"x": 1, "y": 1, "z": -2}]}),
        "world.coral[0].r: missing key",
    ),
    (
        "coral-above-water",
        scenario(world={"coral": [{"x": 1, "y": 1, "z": 0.5, "r": 0.1}]}),
        "world.coral[0].z: must be <= 0, got 0.5",
    ),
    ("camera-flag", scenario(world={"camera": "no"}), "world.camera: expected true or false"),
    ("disk-event", event(disk_free_mb=-1), "events[0].disk_free_mb: must be >= 0, got -1"),
    ("disk-huge", scenario(world={"disk_free_mb": 1e300}), "world.disk_free_mb: must be <= 1e+09"),
]


def test_world_and_disk_events() -> None:
    scn = parse_scenario(
        scenario(
            world={"coral": [{"x": 1, "y": -2, "z": -2.9, "r": 0.2}], "camera_fps": 4},
            events=[{"at_s": 5, "disk_free_mb": 100}],
        ),
        SOURCE,
    )
    assert scn.world.coral == (Coral(1.0, -2.0, -2.9, 0.2),)
    assert scn.world.camera and scn.world.camera_fps == 4.0
    assert scn.disks == (TimedDisk(5.0, 100.0),)
    assert parse_scenario(scenario(), SOURCE).world == WorldParams()


@pytest.mark.parametrize(("data", "want"), [c[1:] for c in BAD], ids=[c[0] for c in BAD])
def test_bad_scenario_names_the_key(data: dict[str, Any], want: str) -> None:
    got = error_of(data)
    assert got.startswith(f"{SOURCE}: {want}"), f"want {SOURCE}: {want}..., got {got!r}"


def test_a_command_beyond_the_limits_may_be_sent_on_purpose() -> None:
    scn = parse_scenario(
        scenario(
            commands=[
                {"at_s": 0, "cmd": "depth", "depth_m": 9.0, "beyond_limits": True},
                {"at_s": 1, "cmd": "motors", "throttles": {6: 0.95}, "beyond_limits": True},
            ]
        ),
        SOURCE,
    )
    assert scn.commands[0].command == DepthCommand(9.0)
    assert scn.commands[1].command == MotorsCommand.of({6: 0.95})


@pytest.mark.parametrize(
    ("fields", "want"),
    [
        ({"cmd": "depth", "depth_m": 70.0}, "depth_m: cannot be sent in a command frame: 70 m "),
        ({"cmd": "motors", "throttles": {6: 1.5}}, "throttles.6: cannot be sent in a command fr"),
        ({"cmd": "accel", "x_mps2": 0, "y_mps2": 0.01, "duration_s": 7000}, "duration_s: cannot"),
    ],
    ids=["depth", "throttle", "duration"],
)
def test_a_command_the_frame_cannot_carry_is_refused_even_beyond_limits(
    fields: dict[str, Any], want: str
) -> None:
    got = error_of(command(**fields, beyond_limits=True))
    assert got.startswith(f"{SOURCE}: commands[0].{want}"), f"want ...{want}, got {got!r}"


# Every command form, in the names of the console as well (registry.py), "-" = "_".
FORMS = [
    ({"cmd": "hold"}, HoldCommand()),
    ({"cmd": "stop"}, StopCommand()),
    ({"cmd": "surface"}, SurfaceCommand()),
    ({"cmd": "status"}, StatusCommand()),
    ({"cmd": "clear"}, ClearCommand()),
    ({"cmd": "depth", "depth_m": 1.3}, DepthCommand(1.3)),
    ({"cmd": "heading", "heading_deg": 45}, HeadingCommand(45.0)),
    ({"cmd": "rotate", "delta_deg": 90}, RotateCommand(90.0)),
    ({"cmd": "accel", "x_mps2": 0.006, "y_mps2": 0}, AccelCommand(0.006, 0.0)),
    (
        {"cmd": "accel", "x_mps2": 0.006, "y_mps2": 0, "duration_s": 40},
        AccelCommand(0.006, 0.0, 40.0),
    ),
    ({"cmd": "motors", "throttles": {6: -0.5, 10: 0.5}}, MotorsCommand.of({6: -0.5, 10: 0.5})),
    ({"cmd": "mission", "mission": "square"}, MissionStartCommand(MissionId.SQUARE)),
    ({"cmd": "mission", "mission": "descend-scan"}, MissionStartCommand(MissionId.DESCEND_SCAN)),
    ({"cmd": "mission_abort"}, MissionAbortCommand()),
    ({"cmd": "mission-abort"}, MissionAbortCommand()),
    ({"cmd": "zero_depth"}, ZeroDepthCommand()),
    ({"cmd": "zero-depth"}, ZeroDepthCommand()),
    ({"cmd": "Zero_Depth"}, ZeroDepthCommand()),
    ({"cmd": "camera", "action": "still"}, CameraCommand(CameraAction.STILL)),
    ({"cmd": "camera", "action": "record"}, CameraCommand(CameraAction.RECORD)),
]


@pytest.mark.parametrize(("fields", "want"), FORMS, ids=[str(f) for f, _ in FORMS])
def test_every_command_form_loads(fields: dict[str, Any], want: Command) -> None:
    got = parse_scenario(command(**fields, settle_s=5), SOURCE).commands[0]
    assert got == TimedCommand(0.0, want, 5.0), f"want {want}, got {got}"


def test_emergency_is_a_broadcast_surface() -> None:
    got = parse_scenario(command(cmd="emergency"), SOURCE).commands[0]
    assert got == TimedCommand(0.0, SurfaceCommand(), broadcast=True), f"got {got}"


COMMAND_BAD = [
    ({"cmd": "depth"}, "commands[0].depth_m: missing key"),
    ({"cmd": "depth", "depth_m": 1, "heading_deg": 3}, "commands[0].heading_deg: unknown key; "),
    (
        {"cmd": "camera", "action": "zoom"},
        "commands[0].action: unknown action 'zoom'; allowed: record, stop, still",
    ),
    ({"cmd": "camera", "action": 1}, "commands[0].action: unknown action 1"),
    ({"cmd": "mission", "mission": "spiral"}, "commands[0].mission: unknown mission 'spiral'"),
    ({"cmd": "depth", "depth_m": "1"}, "commands[0].depth_m: expected a number, got '1'"),
    ({"cmd": "depth", "depth_m": True}, "commands[0].depth_m: expected a number, got True"),
    ({"cmd": "depth", "depth_m": 10**400}, "commands[0].depth_m: expected a number"),
    ({"cmd": "motors", "throttles": {}}, "commands[0].throttles: expected motor: throttle pairs"),
    ({"cmd": "motors", "throttles": {13: 0.1}}, "commands[0].throttles.13: motor must be 1..12"),
    ({"cmd": "motors", "throttles": {"6": 0.1}}, "commands[0].throttles.6: motor must be 1..12"),
    ({"cmd": "motors", "throttles": {6: None}}, "commands[0].throttles.6: expected a number"),
    ({"cmd": "emergency", "depth_m": 1}, "commands[0].depth_m: unknown key; allowed: at_s, bey"),
]


@pytest.mark.parametrize(("fields", "want"), COMMAND_BAD, ids=[w for _, w in COMMAND_BAD])
def test_bad_command_names_the_key(fields: dict[str, Any], want: str) -> None:
    got = error_of(command(**fields))
    assert got.startswith(f"{SOURCE}: {want}"), f"want {SOURCE}: {want}..., got {got!r}"


def test_a_command_without_at_s() -> None:
    got = error_of(scenario(commands=[{"cmd": "hold"}]))
    assert got == f"{SOURCE}: commands[0].at_s: missing key", got


def test_limits_follow_the_scenario_config() -> None:
    deeper = command(cmd="depth", depth_m=3.0) | {"config": {"safety": {"max_depth_m": 4.0}}}
    assert parse_scenario(deeper, SOURCE).commands[0].command == DepthCommand(3.0)
    gentle = command(cmd="motors", throttles={1: 0.7}) | {"config": {"motors": {"cap": 0.6}}}
    assert "allowed: -0.6..0.6 (motors.cap)" in error_of(gentle)


def test_limits_follow_the_config_file(tmp_path: Path) -> None:
    shipped = Path(__file__).resolve().parents[2] / "config" / "zodiaq.yaml"
    text = shipped.read_text(encoding="utf-8").replace("max_depth_m: 2.5", "max_depth_m: 4.0")
    cfg = tmp_path / "deep.yaml"
    cfg.write_text(text, encoding="utf-8")
    data = command(cmd="depth", depth_m=3.0)
    assert parse_scenario(data, SOURCE, cfg).commands[0].command == DepthCommand(3.0)
    assert "safety.max_depth_m" in error_of(data)


def test_config_overrides_are_kept_raw() -> None:
    overrides = {"safety": {"endurance_s": 90, "endurance_hard_s": 120}}
    assert parse_scenario(scenario(config=overrides), SOURCE).config_overrides == overrides


def test_a_broken_config_file_is_its_own_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"^\S*missing.yaml: cannot read file"):
        parse_scenario(scenario(), SOURCE, tmp_path / "missing.yaml")


# ------------------------------------------------------------------------------- reading the file
def test_exponent_forms_are_numbers(tmp_path: Path) -> None:
    scn = load_text(
        tmp_path,
        "name: t\nduration_s: 3.3e3\ncommands:\n"
        "  - {at_s: 0, cmd: accel, x_mps2: 1e-3, y_mps2: 0}\n",
    )
    assert scn.duration_s == 3300.0
    assert scn.commands[0].command.x_mps2 == 1e-3  # type: ignore[union-attr]


def test_a_huge_exponent_is_a_number_and_refused(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match=r"duration_s: must be <= 86400, got 1e\+300$"):
        load_text(tmp_path, "name: t\nduration_s: 1.0e300\ncommands: []\n")


def test_duplicate_keys_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match=r"invalid YAML: found duplicate key 'duration_s'"):
        load_text(tmp_path, "name: t\nduration_s: 10\nduration_s: 20\ncommands: []\n")


@pytest.mark.parametrize(
    "text",
    ["[" * 10_000, "{a: " * 5_000, "name: " + "[" * 400 + "]" * 400],
    ids=["lists", "mappings", "closed-lists"],
)
def test_deep_nesting_is_one_line(tmp_path: Path, text: str) -> None:
    with pytest.raises(ScenarioError) as info:
        load_text(tmp_path, text)
    message = str(info.value)
    assert "\n" not in message and message.startswith(f"{tmp_path / 's.yaml'}: "), message


def test_binary_file(tmp_path: Path) -> None:
    path = tmp_path / "s.yaml"
    path.write_bytes(b"\x89PNG\r\n\x1a\n\x00")
    with pytest.raises(ScenarioError, match=r"s.yaml: not UTF-8 text: byte 0$"):
        load_scenario(str(path))


def test_only_shipped_names_are_looked_up() -> None:
    with pytest.raises(ScenarioError, match=r"^\.\./config/zodiaq: no such file or shipped"):
        load_scenario("../config/zodiaq")


# ------------------------------------------------------------------------------ never a traceback
def _mutations() -> st.SearchStrategy[Any]:
    scalars = st.one_of(
        st.none(),
        st.booleans(),
        st.integers(-(10**30), 10**30),
        st.floats(allow_nan=True, allow_infinity=True),
        st.text(max_size=8),
    )
    return st.recursive(
        scalars,
        lambda inner: (
            st.lists(inner, max_size=3)
            | st.dictionaries(st.text(max_size=8) | st.integers(0, 20), inner, max_size=3)
        ),
        max_leaves=6,
    )


_PATHS = [
    ("name",),
    ("duration_s",),
    ("seed",),
    ("start",),
    ("start", "depth_m"),
    ("plant",),
    ("link",),
    ("link", "loss"),
    ("config",),
    ("config", "safety"),
    ("config", "motors", "cap"),
    ("commands",),
    ("commands", 0),
    ("commands", 0, "at_s"),
    ("commands", 1, "throttles"),
    ("commands", 1, "throttles", 6),
    ("commands", 2, "duration_s"),
    ("events",),
    ("events", 0),
    ("events", 0, "fault"),
    ("events", 0, "fault", "duration_s"),
    ("events", 1, "leak"),
    ("events", 2, "signal"),
    ("events", 3, "link_silence_s"),
    ("events", 4, "push_n"),
    ("score_from_s",),
]


def _valid() -> dict[str, Any]:
    return scenario(
        commands=[
            {"at_s": 0, "cmd": "hold"},
            {"at_s": 1, "cmd": "motors", "throttles": {6: 0.5}},
            {"at_s": 2, "cmd": "accel", "x_mps2": 0.006, "y_mps2": 0.0, "duration_s": 10},
        ],
        events=[
            {"at_s": 5, "fault": {"device": "ms5837", "kind": "stuck", "duration_s": 4}},
            {"at_s": 6, "leak": {"rh_pct_per_min": 2}},
            {"at_s": 8, "signal": "TERM"},
            {"at_s": 9, "link_silence_s": 30},
            {"at_s": 10, "push_n": [0, 0, -0.5], "duration_s": 3},
        ],
        config={"safety": {"endurance_s": 90, "endurance_hard_s": 120}, "motors": {"cap": 0.7}},
        start={"depth_m": 1.0, "heading_deg": 0},
        plant={"net_buoyancy_n": 0.01},
        link={"loss": 0.1},
        score_from_s=5,
    )


@settings(max_examples=100, deadline=None)
@given(st.sampled_from(_PATHS), _mutations())
# Found by it: a key holding a line break, named in the message (an unknown key, a motor number).
@example(("link",), {"\n": None})
@example(("commands", 1, "throttles"), {"\n": None})
def test_any_value_anywhere_loads_or_is_one_line(path: tuple[str | int, ...], value: Any) -> None:
    data = _valid()
    parse_scenario(copy.deepcopy(data), SOURCE)  # the unmutated scenario is valid
    node: Any = data
    for part in path[:-1]:
        node = node[part]
    node[path[-1]] = value
    try:
        parse_scenario(data, SOURCE)
    except ScenarioError as err:
        assert "\n" not in str(err) and str(err).startswith(f"{SOURCE}: "), str(err)


def test_the_readme_example_loads() -> None:
    """The scenario format block of README.md, as written there."""
    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text(encoding="utf-8")
    block = readme.split("### Scenario format\n\n```yaml\n", 1)[1].split("```", 1)[0]
    data = yaml.safe_load(block)
    assert isinstance(parse_scenario(data, "README.md"), Scenario)
