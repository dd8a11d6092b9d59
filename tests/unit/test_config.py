"""Configuration loading and validation (zodiaq_fw.config) against config/zodiaq.yaml."""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import re
import typing
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import pytest
import yaml

from zodiaq_fw.config import (
    CameraConfig,
    Config,
    LoggingConfig,
    MotorWiringConfig,
    SafetyConfig,
    check_config_main,
    config_to_dict,
    deep_merge,
    load_config,
    load_yaml,
    parse_config,
    parse_dataclass,
)
from zodiaq_fw.errors import ConfigError

SHIPPED = Path(__file__).resolve().parents[2] / "config" / "zodiaq.yaml"
SOURCE = "config/zodiaq.yaml"


def shipped_data() -> dict[str, Any]:
    data = yaml.safe_load(SHIPPED.read_text(encoding="utf-8"))
    assert isinstance(data, dict)
    return data


def write_yaml(tmp_path: Path, data: object) -> Path:
    path = tmp_path / "zodiaq.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return path


def error_of(call: Callable[[], object]) -> str:
    with pytest.raises(ConfigError) as info:
        call()
    message = str(info.value)
    assert "\n" not in message, f"want one line, got {message!r}"
    return message


def schema_classes(cls: type = Config) -> Iterator[type]:
    """cls and every dataclass reachable through its annotations."""
    yield cls
    for hint in typing.get_type_hints(cls).values():
        stack = [hint]
        while stack:
            tp = stack.pop()
            if dataclasses.is_dataclass(tp):
                yield from schema_classes(tp)  # type: ignore[arg-type]
            stack.extend(typing.get_args(tp))


# ------------------------------------------------------------------------------- the shipped file
def test_shipped_file_loads_with_the_prototype_values() -> None:
    cfg = load_config(SHIPPED)
    assert cfg.config_version == 1
    assert cfg.motors.cap == 0.8
    assert cfg.motors.k_f_nspr == 3.313e-3
    assert cfg.motors.k_q_nmspr == 3.231e-4
    assert cfg.motors.omega_max_radps == 13.614
    assert cfg.motors.normals == "rule"
    assert cfg.robot.cm_offset_m == (0.0, 0.0, -0.035)
    assert cfg.sensors.depth.address == 0x76
    assert cfg.sensors.depth.surface_pressure_pa is None
    assert cfg.sensors.imu.address == 0x28
    assert cfg.sensors.env.address == 0x44
    assert cfg.link.baudrate == 9600


def test_shipped_wiring_is_the_default_map_of_hardware_md() -> None:
    want = tuple(
        MotorWiringConfig(motor=i, hat_address=0x60 + (i - 1) // 4, channel=(i - 1) % 4 + 1)
        for i in range(1, 13)
    )
    got = load_config(SHIPPED).motors.wiring
    assert got == want, f"want {want}, got {got}"


def test_shipped_file_writes_every_field_out() -> None:
    def missing(cls: type, data: dict[str, Any], path: str) -> Iterator[str]:
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):  # type: ignore[arg-type]
            if f.name not in data:
                yield f"{path}{f.name}"
            elif dataclasses.is_dataclass(hints[f.name]):
                yield from missing(hints[f.name], data[f.name], f"{path}{f.name}.")

    absent = list(missing(Config, shipped_data(), ""))
    assert absent == [], f"want every key in {SHIPPED.name}, missing {absent}"


# The names and defaults the daemon's failsafes and logs read (config/README.md, safety section).
AGREED_DEFAULTS = {
    "safety": {
        "max_depth_m": 2.5,
        "max_depth_margin_m": 0.2,
        "max_hull_temp_c": 60.0,
        "over_temp_s": 10.0,
        "max_hull_rh_pct": 85.0,
        "leak_rh_rise_pct": 10.0,
        "leak_rh_rate_pct_per_min": 1.0,
        "leak_rh_rate_window_s": 120.0,
        "link_loss_s": 600.0,
        "endurance_s": 3000.0,
        "endurance_hard_s": 3600.0,
        "sensor_lost_s": 1.0,
        "loop_stall_s": 1.0,
        "surface_depth_m": 0.1,
        "blind_ascent_throttle": 0.5,
        "blind_ascent_s": 120.0,
        "max_accel_s": 120.0,
        "max_direct_s": 120.0,
        "zero_max_age_s": 21600.0,
    },
    "logging": {"max_file_mb": 50.0, "min_free_mb": 200.0},
}


@pytest.mark.parametrize(
    ("section", "cls"), [("safety", SafetyConfig), ("logging", LoggingConfig)], ids=str
)
def test_failsafe_and_log_keys_have_the_agreed_names_and_defaults(section: str, cls: type) -> None:
    want = AGREED_DEFAULTS[section]
    shipped = getattr(load_config(SHIPPED), section)
    for name, value in want.items():
        assert getattr(cls(), name) == value, f"{section}.{name}: want default {value}"
        assert getattr(shipped, name) == value, f"{section}.{name}: want {value} in the file"


def test_every_number_has_a_lower_and_an_upper_limit() -> None:
    """So a slip such as omega_max_radps: 1e308 (a robot that ACKs and never moves) is refused.

    motors.normals is exempt: each is checked to be a unit vector instead.
    """

    def numeric(tp: Any) -> bool:
        return tp in (int, float) or any(numeric(arg) for arg in typing.get_args(tp))

    unbounded = [
        f"{cls.__name__}.{f.name}"
        for cls in schema_classes()
        for f in dataclasses.fields(cls)  # type: ignore[arg-type]
        if numeric(typing.get_type_hints(cls)[f.name])
        and f.name != "normals"
        and not (
            "choices" in f.metadata
            or ({"min", "gt"} & f.metadata.keys() and {"max", "lt"} & f.metadata.keys())
        )
    ]
    assert unbounded == [], f"want limits on both sides, none on {unbounded}"


def test_every_schema_field_has_a_doc() -> None:
    undocumented = [
        f"{cls.__name__}.{f.name}"
        for cls in schema_classes()
        for f in dataclasses.fields(cls)  # type: ignore[arg-type]
        if not f.metadata.get("doc")
    ]
    assert undocumented == []


def defaults(cls: type, path: tuple[str | int, ...] = ()) -> Iterator[tuple[tuple[Any, ...], Any]]:
    """(key path, default) of every field with a plain default, following the shipped layout."""
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        tp = hints[f.name]
        if f.default is not dataclasses.MISSING:
            yield (*path, f.name), f.default
        if dataclasses.is_dataclass(tp):
            yield from defaults(tp, (*path, f.name))  # type: ignore[arg-type]
        elif typing.get_origin(tp) is tuple and dataclasses.is_dataclass(typing.get_args(tp)[0]):
            yield from defaults(typing.get_args(tp)[0], (*path, f.name, 0))


def test_every_default_passes_its_own_validation() -> None:
    """Defaults are not validated at load time, so put each one in the file and load that."""
    cases = list(defaults(Config))
    assert len(cases) >= 45, f"want >= 45 defaults, got {len(cases)}"
    for path, value in cases:
        data = shipped_data()
        _set(path, list(value) if isinstance(value, tuple) else value)(data)
        cfg: Any = parse_config(data)
        for part in path:
            cfg = cfg[part] if isinstance(part, int) else getattr(cfg, part)
        assert cfg == value, f"{'.'.join(map(str, path))}: want {value!r}, got {cfg!r}"


def test_config_to_dict_is_plain_data_and_round_trips() -> None:
    cfg = load_config(SHIPPED)
    plain = config_to_dict(cfg)
    assert json.loads(json.dumps(plain)) == plain
    assert plain["motors"]["wiring"][11] == {
        "motor": 12,
        "hat_address": 0x62,
        "channel": 4,
        "polarity": 1,
    }
    assert parse_config(plain) == cfg


def test_yaml_hex_and_exponent_forms(tmp_path: Path) -> None:
    text = SHIPPED.read_text(encoding="utf-8")
    text, n_address = re.subn(r"address: 0x28\b", "address: 0x29", text)
    text, n_kf = re.subn(r"k_f_nspr: \S+", "k_f_nspr: 2e-3", text)  # YAML 1.1 alone: a string
    assert (n_address, n_kf) == (1, 1)
    path = tmp_path / "zodiaq.yaml"
    path.write_text(text, encoding="utf-8")
    cfg = load_config(path)
    assert cfg.sensors.imu.address == 0x29
    assert cfg.motors.k_f_nspr == 2e-3


def test_exponent_resolver_does_not_leak_into_yaml_safe_load() -> None:
    assert yaml.safe_load("x: 2e-3") == {"x": "2e-3"}


def test_int_is_accepted_for_float_and_becomes_float() -> None:
    data = shipped_data()
    data["control"]["rate_hz"] = 10
    rate = parse_config(data).control.rate_hz
    assert rate == 10.0 and type(rate) is float


def test_explicit_unit_normals_are_accepted() -> None:
    data = shipped_data()
    eps = math.atan(0.5)
    normals = [[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]
    for k in range(2, 7):
        az = math.radians(90 + (k - 2) * 72)
        up = [math.cos(eps) * math.cos(az), math.cos(eps) * math.sin(az), math.sin(eps)]
        normals += [up, [-c for c in up]]
    normals[2] = [0.0, 0.89443, 0.44721]  # 5 digits as in model.md 2: within 1e-3 of unit length
    data["motors"]["normals"] = normals
    got = parse_config(data).motors.normals
    assert isinstance(got, tuple) and len(got) == 12 and got[2] == (0.0, 0.89443, 0.44721)


# ------------------------------------------------------------------------------------ bad values
def _set(path: tuple[str | int, ...], value: object) -> Callable[[dict[str, Any]], None]:
    def apply(data: dict[str, Any]) -> None:
        node: Any = data
        for part in path[:-1]:
            node = node[part]
        node[path[-1]] = value

    return apply


def _delete(path: tuple[str | int, ...]) -> Callable[[dict[str, Any]], None]:
    def apply(data: dict[str, Any]) -> None:
        node: Any = data
        for part in path[:-1]:
            node = node[part]
        del node[path[-1]]

    return apply


def _both(*changes: Callable[[dict[str, Any]], None]) -> Callable[[dict[str, Any]], None]:
    def apply(data: dict[str, Any]) -> None:
        for change in changes:
            change(data)

    return apply


def _truncate_wiring(data: dict[str, Any]) -> None:
    data["motors"]["wiring"] = data["motors"]["wiring"][:11]


def _one_bad_normal(data: dict[str, Any]) -> None:
    data["motors"]["normals"] = [[0.0, 0.0, 1.0]] * 11 + [[0.0, 0.1, 1.0]]


BAD_VALUES = [
    # (id, change, key path, problem, shown value)
    ("cap-str", _set(("motors", "cap"), "high"), "motors.cap", "wrong type", "'high'"),
    ("rate-bool", _set(("control", "rate_hz"), True), "control.rate_hz", "wrong type", "True"),
    ("bus-float", _set(("sensors", "i2c_bus"), 1.0), "sensors.i2c_bus", "wrong type", "1.0"),
    ("section-int", _set(("robot",), 5), "robot", "wrong type", "5"),
    ("name-int", _set(("robot", "name"), 3), "robot.name", "wrong type", "3"),
    (
        "missing-wiring",
        _delete(("motors", "wiring")),
        "motors.wiring",
        "missing required key",
        "nothing",
    ),
    (
        "missing-nested",
        _delete(("motors", "wiring", 3, "channel")),
        "motors.wiring[3].channel",
        "missing required key",
        "nothing",
    ),
    ("missing-section", _delete(("safety",)), "safety", "missing required key", "nothing"),
    ("unknown-top", _set(("sensor",), {}), "sensor", "unknown key", "{}"),
    (
        "unknown-nested",
        _set(("sensors", "depth", "osrr"), 4096),
        "sensors.depth.osrr",
        "unknown key",
        "4096",
    ),
    ("cap-high", _set(("motors", "cap"), 1.5), "motors.cap", "out of range", "1.5"),
    ("cap-zero", _set(("motors", "cap"), 0), "motors.cap", "out of range", "0"),
    (
        "osr",
        _set(("sensors", "depth", "osr"), 4000),
        "sensors.depth.osr",
        "not an allowed value",
        "4000",
    ),
    (
        "polarity",
        _set(("motors", "wiring", 0, "polarity"), 0),
        "motors.wiring[0].polarity",
        "not an allowed value",
        "0",
    ),
    (
        "curve",
        _set(("motors", "thrust_curve"), "cubic"),
        "motors.thrust_curve",
        "not an allowed value",
        "'cubic'",
    ),
    (
        "normals-typo",
        _set(("motors", "normals"), "rul"),
        "motors.normals",
        "not an allowed value",
        "'rul'",
    ),
    (
        "hat-low",
        _set(("motors", "wiring", 2, "hat_address"), 0x30),
        "motors.wiring[2].hat_address",
        "out of range",
        "48 (0x30)",
    ),
    (
        "hat-allcall",
        _set(("motors", "wiring", 2, "hat_address"), 0x70),
        "motors.wiring[2].hat_address",
        "reserved value",
        "112 (0x70)",
    ),
    (
        "imu-address",
        _set(("sensors", "imu", "address"), 0x30),
        "sensors.imu.address",
        "not an allowed value",
        "48 (0x30)",
    ),
    ("nan", _set(("robot", "mass_kg"), math.nan), "robot.mass_kg", "not a finite number", "nan"),
    (
        "inf",
        _set(("control", "rate_hz"), math.inf),
        "control.rate_hz",
        "not a finite number",
        "inf",
    ),
    (
        "vector-nan",
        _set(("robot", "cm_offset_m"), [0.0, math.nan, 0.0]),
        "robot.cm_offset_m[1]",
        "not a finite number",
        "nan",
    ),
    (
        "vector-short",
        _set(("robot", "cm_offset_m"), [0.0, 0.0]),
        "robot.cm_offset_m",
        "wrong length 2",
        "[0.0, 0.0]",
    ),
    (
        "vector-long",
        _set(("sensors", "imu", "mag_hard_iron_ut"), [1, 2, 3, 4]),
        "sensors.imu.mag_hard_iron_ut",
        "wrong length 4",
        "[1, 2, 3, 4]",
    ),
    (
        "vector-element",
        _set(("robot", "cm_offset_m"), [0.0, 0.0, 0.3]),
        "robot.cm_offset_m[2]",
        "out of range",
        "0.3",
    ),
    # Slower than a reading in 4 s, a 5 s SHT31 fault could fire hull_sensor_lost (10 s).
    (
        "env-slow",
        _set(("sensors", "env", "rate_hz"), 0.2),
        "sensors.env.rate_hz",
        "out of range",
        "0.2",
    ),
    ("wiring-short", _truncate_wiring, "motors.wiring", "wrong length 11", "[{'motor': 1"),
    (
        "duplicate-motor",
        _set(("motors", "wiring", 5, "motor"), 3),
        "motors.wiring[5].motor",
        "duplicate motor",
        "3",
    ),
    (
        "duplicate-channel",
        _set(("motors", "wiring", 5, "channel"), 1),
        "motors.wiring[5]",
        "duplicate HAT channel",
        "'hat_address 0x61 channel 1'",
    ),
    # absurd values that would leave a robot which ACKs every command and never moves
    (
        "omega-absurd",
        _set(("motors", "omega_max_radps"), 1e308),
        "motors.omega_max_radps",
        "out of range",
        "1e+308",
    ),
    ("kf-absurd", _set(("motors", "k_f_nspr"), 1e300), "motors.k_f_nspr", "out of range", "1e+300"),
    ("kq-high", _set(("motors", "k_q_nmspr"), 2.0), "motors.k_q_nmspr", "out of range", "2.0"),
    (
        "inertia-absurd",
        _set(("robot", "inertia_zz_kgm2"), 1e300),
        "robot.inertia_zz_kgm2",
        "out of range",
        "1e+300",
    ),
    (
        "link-loss-zero",
        _set(("safety", "link_loss_s"), 0),
        "safety.link_loss_s",
        "out of range",
        "0",
    ),
    (
        "free-negative",
        _set(("logging", "min_free_mb"), -1),
        "logging.min_free_mb",
        "out of range",
        "-1",
    ),
    # timeouts shorter than what they time out
    (
        "timeout-vs-imu",
        _both(_set(("sensors", "imu", "rate_hz"), 5.0), _set(("control", "sensor_timeout_s"), 0.1)),
        "control.sensor_timeout_s",
        "not longer than the period of sensors.imu.rate_hz",
        "0.1",
    ),
    (
        "timeout-vs-depth",
        _set(("sensors", "depth", "rate_hz"), 1.0),
        "control.sensor_timeout_s",
        "not longer than the period of sensors.depth.rate_hz",
        "1.0",
    ),
    (
        "timeout-vs-tick",
        _both(_set(("control", "rate_hz"), 5.0), _set(("control", "sensor_timeout_s"), 0.2)),
        "control.sensor_timeout_s",
        "not longer than the period of control.rate_hz",
        "0.2",
    ),
    (
        "lost-vs-depth",
        _both(_set(("sensors", "depth", "rate_hz"), 2.0), _set(("safety", "sensor_lost_s"), 0.4)),
        "safety.sensor_lost_s",
        "not longer than the period of sensors.depth.rate_hz",
        "0.4",
    ),
    (
        "stall-vs-tick",
        _both(_set(("control", "rate_hz"), 5.0), _set(("safety", "loop_stall_s"), 0.1)),
        "safety.loop_stall_s",
        "not longer than the period of control.rate_hz",
        "0.1",
    ),
    (
        "endurance",
        _set(("safety", "endurance_hard_s"), 3000.0),
        "safety.endurance_hard_s",
        "not longer than safety.endurance_s",
        "3000.0",
    ),
    (
        "blind-above-cap",
        _set(("safety", "blind_ascent_throttle"), 0.9),
        "safety.blind_ascent_throttle",
        "above motors.cap",
        "0.9",
    ),
    (
        "surface-below-max",
        _both(_set(("safety", "max_depth_m"), 0.5), _set(("safety", "surface_depth_m"), 0.5)),
        "safety.surface_depth_m",
        "not shallower than safety.max_depth_m",
        "0.5",
    ),
    ("not-unit", _one_bad_normal, "motors.normals[11]", "not a unit vector", "(0.0, 0.1, 1.0)"),
    ("empty-path", _set(("link", "key_file"), ""), "link.key_file", "wrong length", "''"),
    (
        "same-address",
        _set(("link", "surface_address"), 7),
        "link.surface_address",
        "same as link.address",
        "7",
    ),
    (
        "surface-pa",
        _set(("sensors", "depth", "surface_pressure_pa"), 1013),
        "sensors.depth.surface_pressure_pa",
        "out of range",
        "1013",
    ),
    ("camera-face", _set(("camera", "face"), 13), "camera.face", "out of range", "13"),
    (
        "camera-size",
        _set(("camera", "resolution"), [320]),
        "camera.resolution",
        "wrong length 1",
        "[320]",
    ),
    ("camera-fps", _set(("camera", "fps"), 0), "camera.fps", "out of range", "0"),
    ("version-2", _set(("config_version",), 2), "config_version", "unsupported version", "2"),
    ("version-str", _set(("config_version",), "1"), "config_version", "unsupported version", "'1'"),
    (
        "version-bool",
        _set(("config_version",), True),
        "config_version",
        "unsupported version",
        "True",
    ),
    (
        "version-missing",
        _delete(("config_version",)),
        "config_version",
        "missing required key",
        "nothing",
    ),
]


@pytest.mark.parametrize(
    ("change", "key_path", "problem", "shown"),
    [case[1:] for case in BAD_VALUES],
    ids=[case[0] for case in BAD_VALUES],
)
def test_bad_value_names_key_path_and_value(
    tmp_path: Path,
    change: Callable[[dict[str, Any]], None],
    key_path: str,
    problem: str,
    shown: str,
) -> None:
    data = shipped_data()
    change(data)
    path = write_yaml(tmp_path, data)
    message = error_of(lambda: load_config(path))
    want = f"{path}: {key_path}: {problem}: got {shown}"
    assert message.startswith(want), f"want {want!r}..., got {message!r}"
    assert "; allowed: " in message


@pytest.mark.parametrize(
    ("change", "want"),
    [
        (
            _set(("motors", "cap"), 1.5),
            "config/zodiaq.yaml: motors.cap: out of range: got 1.5; allowed: 0 < cap <= 1",
        ),
        (
            _set(("sensors", "depth", "osrr"), 4096),
            "config/zodiaq.yaml: sensors.depth.osrr: "
            "unknown key: got 4096; allowed: one of part, address, osr, rate_hz, "
            "temperature_every, noise_m, zero_samples, surface_pressure_pa, zero_file "
            "(did you mean 'osr'?)",
        ),
        (
            _set(("sensors", "env", "address"), 0x46),
            "config/zodiaq.yaml: sensors.env.address: "
            "not an allowed value: got 70 (0x46); allowed: one of 0x44, 0x45",
        ),
        (
            _set(("motors", "wiring", 5, "motor"), 3),
            "config/zodiaq.yaml: motors.wiring[5].motor: "
            "duplicate motor: got 3; allowed: each of motors 1..12 exactly once "
            "(motor 3 is also at motors.wiring[2])",
        ),
        (
            _both(
                _set(("sensors", "imu", "rate_hz"), 5.0),
                _set(("control", "sensor_timeout_s"), 0.1),
            ),
            "config/zodiaq.yaml: control.sensor_timeout_s: not longer than the period of "
            "sensors.imu.rate_hz: got 0.1; allowed: more than 1 / sensors.imu.rate_hz = 0.2 s "
            "(else every sample is stale and every command is NAKed BUSY)",
        ),
    ],
    ids=["range", "unknown", "hex-choices", "duplicate", "timeout"],
)
def test_whole_message(change: Callable[[dict[str, Any]], None], want: str) -> None:
    data = shipped_data()
    change(data)
    got = error_of(lambda: parse_config(data, SOURCE))
    assert got == want, f"want {want!r}, got {got!r}"


def test_parse_config_does_not_change_its_input() -> None:
    data = shipped_data()
    before = copy.deepcopy(data)
    parse_config(data)
    assert data == before


# ------------------------------------------------------------------------------ file-level errors
BAD_FILES = [
    ("syntax", b"config_version: 1\nrobot:\n  mass_kg: [1, 2\n", "line 4, column 1: invalid YAML"),
    ("tab", b"config_version: 1\n\trobot: {}\n", "line 2, column 1: invalid YAML"),
    (
        "duplicate-key",
        b"config_version: 1\nmotors:\n  cap: 0.5\n  cap: 0.7\n",
        "line 4, column 3: invalid YAML: found duplicate key 'cap'",
    ),
    ("list", b"- 1\n- 2\n", "top level: not a mapping: got [1, 2]"),
    ("scalar", b"zodiaq\n", "top level: not a mapping: got 'zodiaq'"),
    ("empty", b"", "top level: not a mapping: got None"),
    ("version", b"config_version: 2\nrobot: {}\n", "config_version: unsupported version: got 2"),
    ("not-utf8", b"config_version: 1\nname: \xff\n", "not UTF-8 text: byte 24"),
    ("nested-lists", b"[" * 10_000, "invalid YAML: lists or mappings nested too deeply to read"),
    ("nested-maps", b"{a: " * 5_000, "invalid YAML: lists or mappings nested too deeply to read"),
]


@pytest.mark.parametrize(
    ("content", "want"), [c[1:] for c in BAD_FILES], ids=[c[0] for c in BAD_FILES]
)
def test_bad_file(tmp_path: Path, content: bytes, want: str) -> None:
    path = tmp_path / "bad.yaml"
    path.write_bytes(content)
    message = error_of(lambda: load_config(path))
    assert message.startswith(f"{path}: {want}"), f"want {path}: {want}..., got {message!r}"


@pytest.mark.parametrize("name", ["missing.yaml", "."], ids=["missing", "directory"])
def test_unreadable_file(tmp_path: Path, name: str) -> None:
    path = tmp_path / name
    message = error_of(lambda: load_config(path))
    assert message.startswith(f"{path}: cannot read file: "), message


def test_config_error_is_a_value_error() -> None:
    with pytest.raises(ValueError):
        parse_config([])


def test_load_yaml_rules() -> None:
    assert load_yaml(b"a: 1.0e300\nb: 1e-3\nc: 3.3e3\n", "x") == {
        "a": 1e300,
        "b": 1e-3,
        "c": 3300.0,
    }
    with pytest.raises(ConfigError, match=r"^x: line 2, column 1: invalid YAML: found duplicate"):
        load_yaml(b"a: 1\na: 2\n", "x")


# ------------------------------------------------------------------------------------- overrides
def test_deep_merge() -> None:
    base = {"a": {"b": 1, "c": [1, 2]}, "d": 2}
    over = {"a": {"c": [3], "e": {"f": 4}}, "d": {"g": 5}}
    before = copy.deepcopy((base, over))
    assert deep_merge(base, over) == {"a": {"b": 1, "c": [3], "e": {"f": 4}}, "d": {"g": 5}}
    assert (base, over) == before, "inputs unchanged"


def test_overrides_are_merged_over_the_file() -> None:
    shipped = load_config(SHIPPED)
    cfg = load_config(SHIPPED, {"safety": {"endurance_s": 90, "endurance_hard_s": 120}})
    assert (cfg.safety.endurance_s, cfg.safety.endurance_hard_s) == (90.0, 120.0)
    assert cfg.safety.max_depth_m == 2.5, "the keys not overridden keep the file's values"
    assert dataclasses.replace(cfg, safety=shipped.safety) == shipped


@pytest.mark.parametrize(
    ("overrides", "want"),
    [
        (
            {"safety": {"endurance_s": 1e9}},
            "scn.yaml: config.safety.endurance_s: out of range: got 1000000000.0",
        ),
        ({"safety": {"endurnce_s": 90}}, "scn.yaml: config.safety.endurnce_s: unknown key"),
        ({"safety": 5}, "scn.yaml: config.safety: wrong type: got 5"),
        ({7: 1}, "scn.yaml: config.7: unknown key"),
        ({"motors": {"wiring": []}}, "scn.yaml: config.motors.wiring: wrong length 0"),
        (
            {"motors": {"wiring": [{"motor": 1}] * 12}},
            "scn.yaml: config.motors.wiring[0].hat_address: missing required key",
        ),
        (
            # the key at fault is the file's, the other of the cross-field check the scenario's
            {"safety": {"endurance_s": 9000}},
            "scn.yaml: config.safety.endurance_hard_s: not longer than safety.endurance_s: "
            "got 3600.0; allowed: more than safety.endurance_s = 9000 s",
        ),
        (
            {"sensors": {"imu": {"rate_hz": 5}}, "control": {"sensor_timeout_s": 0.1}},
            "scn.yaml: config.control.sensor_timeout_s: not longer than the period of "
            "sensors.imu.rate_hz",
        ),
    ],
    ids=["range", "unknown", "section", "int-key", "list", "in-list", "cross", "timeout"],
)
def test_a_bad_override_names_the_overrides(overrides: dict[Any, Any], want: str) -> None:
    got = error_of(lambda: load_config(SHIPPED, overrides, overrides_source="scn.yaml"))
    assert got.startswith(want), f"want {want!r}..., got {got!r}"


def test_overrides_source_defaults_to_scenario() -> None:
    got = error_of(lambda: load_config(SHIPPED, {"safety": {"endurance_s": 1e9}}))
    assert got.startswith("scenario: config.safety.endurance_s: out of range"), got


def test_a_bad_file_key_names_the_file_even_with_overrides(tmp_path: Path) -> None:
    data = shipped_data()
    data["motors"]["cap"] = 1.5
    path = write_yaml(tmp_path, data)
    got = error_of(lambda: load_config(path, {"safety": {"endurance_s": 90}}, overrides_source="s"))
    assert got.startswith(f"{path}: motors.cap: out of range: got 1.5"), got


# ------------------------------------------------------------------------------ check_config_main
def test_check_config_main_ok(capsys: pytest.CaptureFixture[str]) -> None:
    assert check_config_main(SHIPPED) == 0
    out, err = capsys.readouterr()
    assert (out, err) == (f"OK: {SHIPPED}\n", "")


@pytest.mark.parametrize(
    ("content", "want"),
    [
        ("config_version: 1\n", ": robot: missing required key"),
        ("config_version: [\n", "invalid YAML"),
    ],
    ids=["invalid", "syntax"],
)
def test_check_config_main_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], content: str, want: str
) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(content, encoding="utf-8")
    assert check_config_main(path) == 2
    out, err = capsys.readouterr()
    assert out == ""
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"{path}: ") and want in lines[0], f"got {err!r}"


def test_check_config_main_missing_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "none.yaml"
    assert check_config_main(path) == 2
    out, err = capsys.readouterr()
    assert (out, err) == ("", f"{path}: cannot read file: No such file or directory\n")


# ------------------------------------------------------------------- the generic parser, directly
@dataclass(frozen=True, kw_only=True)
class _Inner:
    flag: bool = field(default=False, metadata={"doc": "a switch"})


@dataclass(frozen=True, kw_only=True)
class _Sample:
    limit: int | None = field(default=None, metadata={"doc": "optional", "min": 0, "max": 9})
    tags: tuple[str, ...] = field(default=(), metadata={"doc": "names"})
    inner: _Inner = field(default_factory=_Inner, metadata={"doc": "nested"})
    level: Literal[1, 2] = field(default=1, metadata={"doc": "a choice"})


@pytest.mark.parametrize(
    ("data", "want"),
    [
        ({}, _Sample()),
        ({"limit": None}, _Sample(limit=None)),
        ({"limit": 4}, _Sample(limit=4)),
        ({"tags": ["a", "b"]}, _Sample(tags=("a", "b"))),
        ({"inner": {"flag": True}}, _Sample(inner=_Inner(flag=True))),
        ({"level": 2}, _Sample(level=2)),
    ],
)
def test_generic_parser_accepts(data: dict[str, Any], want: _Sample) -> None:
    assert parse_dataclass(_Sample, data) == want


@pytest.mark.parametrize(
    ("data", "want"),
    [
        ({"limit": 10}, "<config>: limit: out of range: got 10; allowed: 0 <= limit <= 9"),
        (
            {"limit": "x"},
            "<config>: limit: wrong type: got 'x'; allowed: an integer, 0 <= limit <= 9 or null",
        ),
        ({"tags": ["a", 1]}, "<config>: tags[1]: wrong type: got 1; allowed: a string"),
        ({"inner": {"flag": 1}}, "<config>: inner.flag: wrong type: got 1; allowed: true or false"),
        (
            {"inner": {"flag": "yes"}},
            "<config>: inner.flag: wrong type: got 'yes'; allowed: true or false",
        ),
        (
            {"inner": {"flagg": True}},
            "<config>: inner.flagg: unknown key: got True; "
            "allowed: one of flag (did you mean 'flag'?)",
        ),
        ({"level": True}, "<config>: level: not an allowed value: got True; allowed: one of 1, 2"),
        ({"level": 1.0}, "<config>: level: not an allowed value: got 1.0; allowed: one of 1, 2"),
        (
            {"limit": "x" * 200},
            "<config>: limit: wrong type: got '" + "x" * 75 + " ...; "
            "allowed: an integer, 0 <= limit <= 9 or null",
        ),
        ({7: 1}, "<config>: 7: unknown key: got 1; allowed: one of limit, tags, inner, level"),
        (
            {"a\nb": 1},
            "<config>: 'a\\nb': unknown key: got 1; allowed: one of limit, tags, inner, level",
        ),
    ],
    ids=[
        "range",
        "optional-type",
        "list-element",
        "bool-int",
        "bool-str",
        "nested-unknown",
        "literal-bool",
        "literal-float",
        "long-value",
        "int-key",
        "newline-key",
    ],
)
def test_generic_parser_refuses(data: dict[object, Any], want: str) -> None:
    got = error_of(lambda: parse_dataclass(_Sample, data))
    assert got == want, f"want {want!r}, got {got!r}"


def test_the_camera_section_may_be_left_out(tmp_path: Path) -> None:
    data = shipped_data()
    del data["camera"]
    cfg = load_config(write_yaml(tmp_path, data))
    assert cfg.camera == CameraConfig() and cfg.camera.enabled


def test_the_motor_monitor_section_may_be_left_out(tmp_path: Path) -> None:
    data = shipped_data()
    del data["motors"]["monitor"]
    cfg = load_config(write_yaml(tmp_path, data))
    assert cfg.motors.monitor.enabled and cfg.motors.monitor.beta_dead == 0.7


@pytest.mark.parametrize(
    ("key", "value", "part"),
    [
        ("beta_dead", 1.5, "motors.monitor.beta_dead"),
        ("probe_s", 0.2, "motors.monitor.probe_s"),
        ("beta_suspect", 0.9, "motors.monitor.beta_suspect: above beta_dead"),
    ],
)
def test_motor_monitor_thresholds_are_checked(
    tmp_path: Path, key: str, value: float, part: str
) -> None:
    data = shipped_data()
    data["motors"]["monitor"][key] = value
    got = error_of(lambda: load_config(write_yaml(tmp_path, data)))
    assert part in got, f"want {part!r} in {got!r}"
