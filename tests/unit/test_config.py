from __future__ import annotations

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
