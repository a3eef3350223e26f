from __future__ import annotations

import dataclasses
import typing
from pathlib import Path

import pytest

from huskyloc.config import Config, load_config, parse_override
from huskyloc.errors import ConfigError


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "c.yaml"
    path.write_text(text)
    return path


def test_defaults_file_loads() -> None:
    config = load_config(Path("config/huskyloc.yaml"))
    assert config.base.backend == "sim"
    assert config.base.cmd_timeout_s == 0.25
    assert config.capture.trigger_distance_m == 0.10


@pytest.mark.parametrize(
    ("text", "key", "fragment"),
    [
        ("beacon:\n  url: 3\n", "beacon.url", "expected a string, got 3"),
        ("beacon:\n  uri: x\n", "beacon.uri", "unknown key"),
        ("base:\n  cmd_timeout_s: 0\n", "base.cmd_timeout_s", "must be > 0.0"),
        ("base:\n  backend: a100\n", "base.backend", "expected one of"),
        ("base:\n  a200:\n    baudrate: fast\n", "base.a200.baudrate", "expected an integer"),
        ("pose:\n  map_from_beacon: [1, 2]\n", "pose.map_from_beacon", "3 items"),
        ("camera:\n  fps: true\n", "camera.fps", "expected a number"),
        ("beacon: []\n", "beacon", "expected a mapping"),
    ],
)
def test_errors_name_file_and_key(tmp_path: Path, text: str, key: str, fragment: str) -> None:
    path = write(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert info.value.key_path == key
    assert str(path) in str(info.value)
    assert fragment in str(info.value)


def test_override_applies_and_is_blamed(tmp_path: Path) -> None:
    path = write(tmp_path, "beacon:\n  url: /dev/ttyACM0\n")
    config = load_config(path, ["beacon.address=7", "base.a200.url=loop://"])
    assert config.beacon.address == 7
    assert config.beacon.url == "/dev/ttyACM0"
    assert config.base.a200.url == "loop://"
    with pytest.raises(ConfigError) as info:
        load_config(path, ["beacon.address=[1]"])
    assert info.value.source == "--set beacon.address=[1]"


def test_parse_override_yaml_values() -> None:
    assert parse_override("a.b=0.5") == (["a", "b"], 0.5)
    assert parse_override("a=true") == (["a"], True)
    with pytest.raises(ConfigError):
        parse_override("novalue")


def test_bad_yaml_and_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="invalid YAML"):
        load_config(write(tmp_path, "a: [\n"))
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "missing.yaml")


def test_frozen_and_plain_dict() -> None:
    config = load_config(None)
    with pytest.raises(AttributeError):
        config.base.cmd_timeout_s = 1.0  # type: ignore[misc]
    data = config.as_dict()
    assert data["base"]["a200"]["baudrate"] == 115200
    assert isinstance(Config(), Config)


# --- every value has a physical range; NaN, inf, empty strings and odd files are refused ---

def _fields(cls: type = Config, prefix: str = "") -> list[tuple[str, object, dataclasses.Field[object]]]:
    """(key path, type, field) of every leaf of the schema."""
    hints = typing.get_type_hints(cls)
    out: list[tuple[str, object, dataclasses.Field[object]]] = []
    for f in dataclasses.fields(cls):
        if f.name == "source":
            continue
        tp = hints[f.name]
        if dataclasses.is_dataclass(tp):
            out += _fields(typing.cast(type, tp), f"{prefix}{f.name}.")
        else:
            out.append((f"{prefix}{f.name}", tp, f))
    return out


def _numeric(tp: object) -> bool:
    args = typing.get_args(tp)
    return tp in (int, float) or any(_numeric(a) for a in args if a is not type(None) and a is not Ellipsis)


def _has_float(tp: object) -> bool:
    return tp is float or any(_has_float(a) for a in typing.get_args(tp))


def _has_str(tp: object) -> bool:
    return tp is str or any(_has_str(a) for a in typing.get_args(tp))


NUMERIC = [(path, f) for path, tp, f in _fields() if _numeric(tp) and tp is not bool]
def _tuple_len(tp: object) -> int | None:
    """Elements of a fixed tuple (1 for tuple[T, ...]); None for a scalar."""
    if typing.get_origin(tp) is tuple:
        args = typing.get_args(tp)
        return 1 if len(args) == 2 and args[1] is Ellipsis else len(args)
    lengths = [n for a in typing.get_args(tp) if (n := _tuple_len(a)) is not None]
    return lengths[0] if lengths else None


def _value(tp: object, value: str) -> str:
    """``value`` as an override for a field of type ``tp``: in the first element of a tuple
    (the others valid), else alone."""
    n = _tuple_len(tp)
    return value if n is None else f"[{value}{', 0' * (n - 1)}]"


FLOATS = [(path, tp) for path, tp, _ in _fields() if _has_float(tp)]
STRINGS = [(path, tp) for path, tp, _ in _fields() if _has_str(tp) and typing.get_origin(tp) is not typing.Literal]


@pytest.mark.parametrize(("path", "f"), NUMERIC, ids=[p for p, _ in NUMERIC])
def test_every_number_has_a_lower_and_an_upper_bound(path: str, f: dataclasses.Field[object]) -> None:
    meta = f.metadata
    assert meta.get("ge") is not None or meta.get("gt") is not None, f"{path}: no lower bound"
    assert meta.get("le") is not None or meta.get("lt") is not None, f"{path}: no upper bound"


@pytest.mark.parametrize(("path", "tp"), FLOATS, ids=[p for p, _ in FLOATS])
@pytest.mark.parametrize("value", [".nan", ".inf", "-.inf", "1e999"])
def test_nan_and_infinity_are_refused_everywhere(path: str, tp: object, value: str) -> None:
    with pytest.raises(ConfigError) as info:
        load_config(None, [f"{path}={_value(tp, value)}"])
    assert info.value.key_path.startswith(path) and "finite" in info.value.message


@pytest.mark.parametrize(("path", "tp"), STRINGS, ids=[p for p, _ in STRINGS])
@pytest.mark.parametrize("value", ["''", "'   '"])
def test_empty_strings_are_refused_everywhere(path: str, tp: object, value: str) -> None:
    with pytest.raises(ConfigError) as info:
        load_config(None, [f"{path}={_value(tp, value)}"])
    assert info.value.key_path.startswith(path) and "non-empty" in info.value.message


@pytest.mark.parametrize(
    ("override", "key", "fragment"),
    [
        ("sim.seed=-1", "sim.seed", ">= 0"),
        ("base.cmd_timeout_s=5", "base.cmd_timeout_s", "<= 1.0"),
        ("nav.watchdog_s=1e9", "nav.watchdog_s", "<= 30.0"),
        ("nav.pose_timeout_s=3600", "nav.pose_timeout_s", "<= 30.0"),
        ("capture.max_pose_age_s=100", "capture.max_pose_age_s", "<= 2.0"),
        ("pose.max_pose_gap_s=100", "pose.max_pose_gap_s", "<= 2.0"),
        ("base.max_linear_mps=3", "base.max_linear_mps", "<= 2.0"),
        ("base.max_linear_mps=1.5", "base.max_linear_mps", "sim platform's limit of 1.0"),
        ("base.max_angular_radps=5", "base.max_angular_radps", "<= 2.0"),
        ("capture.accel_mps2=1e6", "capture.accel_mps2", "<= 10.0"),
        ("camera.read_timeout_s=1e6", "camera.read_timeout_s", "<= 10.0"),
        ("capture.max_collisions=1000000", "capture.max_collisions", "<= 100"),
        ("pose.map_from_beacon=[0, 0, 7]", "pose.map_from_beacon[2]", "<= 6.28"),
        ("pose.map_from_beacon=[.nan, 0, 0]", "pose.map_from_beacon[0]", "finite"),
        ("pose.camera_offset_m=[0, 5]", "pose.camera_offset_m[1]", "<= 2.0"),
        ('beacon.url="a\\0b"', "beacon.url", "NUL"),  # YAML's escape for a NUL character
    ],
)
def test_physical_ranges(override: str, key: str, fragment: str) -> None:
    with pytest.raises(ConfigError) as info:
        load_config(None, [override])
    assert info.value.key_path == key
    assert info.value.source == f"--set {override}"  # blamed on the override that gave it
    assert fragment in info.value.message


def test_a300_may_go_faster_than_the_a200() -> None:
    config = load_config(None, ["base.backend=a300", "base.max_linear_mps=1.5"])
    assert config.base.max_linear_mps == 1.5
    with pytest.raises(ConfigError, match=r"a200 platform's limit of 1\.0"):
        load_config(None, ["base.backend=a200", "base.max_linear_mps=1.5"])


def test_non_utf8_file_names_the_file_and_offset(tmp_path: Path) -> None:
    path = tmp_path / "latin1.yaml"
    path.write_bytes(b"beacon:\n  url: caf\xe9\n")
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert str(path) in str(info.value) and "not UTF-8" in str(info.value) and "offset 18" in str(info.value)


BILLION_LAUGHS = "a: &a [lol, lol, lol, lol, lol, lol, lol, lol, lol]\n" + "".join(
    f"{chr(ord('a') + i + 1)}: &{chr(ord('a') + i + 1)} [{', '.join(['*' + chr(ord('a') + i)] * 9)}]\n"
    for i in range(8))


@pytest.mark.timeout(60)
def test_alias_bombs_deep_nesting_and_huge_files_are_refused(tmp_path: Path) -> None:
    cases = {
        "bomb": (BILLION_LAUGHS, "expands to more than"),
        "deep": ("a: " + "[" * 5000 + "]" * 5000 + "\n", "nested deeper than"),
        "huge": ("# " + "x" * (2 << 20) + "\n", "larger than"),
        "dup": ("beacon:\n  url: a\nbeacon:\n  url: b\n", "duplicate key 'beacon'"),
        "timestamp": ("sim:\n  world: !!timestamp 2020-13-45\n", "invalid YAML value"),
    }
    for name, (text, fragment) in cases.items():
        path = tmp_path / f"{name}.yaml"
        path.write_text(text)
        with pytest.raises(ConfigError) as info:
            load_config(path)
        assert fragment in str(info.value), name
        assert "\n" not in str(info.value), name  # one line


def test_yaml_syntax_error_is_one_line_with_its_position(tmp_path: Path) -> None:
    with pytest.raises(ConfigError) as info:
        load_config(write(tmp_path, "beacon:\n  url: [\n"))
    assert "\n" not in str(info.value) and "line 3" in str(info.value)


def test_keys_must_be_strings(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="keys must be strings"):
        load_config(write(tmp_path, "beacon:\n  1: x\n  url: y\n"))


def test_every_shipped_config_loads() -> None:
    paths = sorted((Path(__file__).resolve().parents[2] / "config").glob("*.yaml"))
    assert paths, "no shipped config found"
    for path in paths:
        load_config(path)
