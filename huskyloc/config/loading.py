"""Loading: YAML read within limits (:func:`safe_yaml`), ``--set`` overrides, and the typed
build into :class:`~huskyloc.config.sections.Config` (``huskyloc.schema``)."""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml

from huskyloc.config.sections import Config
from huskyloc.errors import ConfigError
from huskyloc.schema import build

__all__ = ["ETC_CONFIG", "MAX_CONFIG_BYTES", "default_config_path", "load_config", "parse_override", "safe_yaml"]

ETC_CONFIG = Path("/etc/huskyloc/huskyloc.yaml")


def default_config_path() -> Path | None:
    for candidate in (Path("config/huskyloc.yaml"), ETC_CONFIG):
        if candidate.is_file():
            return candidate
    return None


#: limits on what a config file may make the YAML parser do: a config is a few kB, and a small
#: file of nested aliases ("billion laughs") would otherwise expand to billions of nodes
MAX_CONFIG_BYTES = 1 << 20
MAX_YAML_DEPTH = 32
MAX_YAML_NODES = 100_000


class _YamlRefusedError(Exception):
    """The document is beyond the limits above (raised inside the loader, mapped to ConfigError)."""


class _GuardedLoader(yaml.SafeLoader):
    """``safe_load`` with a nesting limit, an expanded-size limit (aliases count at their full
    size) and duplicate keys refused (otherwise the last one silently wins)."""

    def __init__(self, stream: str):
        super().__init__(stream)
        self._depth = 0

    def compose_node(self, parent: Any, index: Any) -> Any:
        self._depth += 1
        try:
            if self._depth > MAX_YAML_DEPTH:
                raise _YamlRefusedError(f"nested deeper than {MAX_YAML_DEPTH} levels")
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_mapping(self, node: Any, deep: bool = False) -> Any:
        seen: set[str] = set()
        for key_node, _ in node.value:
            if isinstance(key_node, yaml.ScalarNode) and key_node.tag != "tag:yaml.org,2002:merge":
                if key_node.value in seen:
                    line = key_node.start_mark.line + 1
                    raise _YamlRefusedError(f"line {line}: duplicate key {key_node.value!r}")
                seen.add(key_node.value)
        return super().construct_mapping(node, deep)


# PyYAML follows YAML 1.1, where `1e-4` and `1.0e6` are strings (a float needs a dot and a signed
# exponent); take them as numbers, as YAML 1.2 and every user do
_GuardedLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float", re.compile(r"^[-+]?[0-9][0-9_]*(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"))


def _expanded_nodes(node: Any, memo: dict[int, int]) -> int:
    """Nodes the document has once every alias is replaced by what it names."""
    known = memo.get(id(node))
    if known is not None:
        return known
    memo[id(node)] = 1  # a recursive alias counts once here; the limit still stops its growth
    total = 1
    if isinstance(node, yaml.SequenceNode):
        total += sum(_expanded_nodes(child, memo) for child in node.value)
    elif isinstance(node, yaml.MappingNode):
        total += sum(_expanded_nodes(k, memo) + _expanded_nodes(v, memo) for k, v in node.value)
    memo[id(node)] = min(total, MAX_YAML_NODES + 1)
    return memo[id(node)]


def safe_yaml(text: str) -> Any:
    """``yaml.safe_load`` within the limits above. Raises ValueError with a one-line reason."""
    if len(text) > MAX_CONFIG_BYTES:
        raise ValueError(f"larger than {MAX_CONFIG_BYTES} bytes; a config is a few kB")
    loader = _GuardedLoader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        if _expanded_nodes(node, {}) > MAX_YAML_NODES:
            raise _YamlRefusedError(f"expands to more than {MAX_YAML_NODES} nodes (aliases of aliases?)")
        return loader.construct_document(node)
    except _YamlRefusedError as exc:
        raise ValueError(str(exc)) from None
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
        raise ValueError(f"invalid YAML: {where}{exc.problem or exc.context}") from None
    except yaml.YAMLError as exc:
        raise ValueError(f"invalid YAML: {' '.join(str(exc).split())}") from None
    except (TypeError, OverflowError, RecursionError, UnicodeError) as exc:  # e.g. `!!timestamp 2020-13-45`
        raise ValueError(f"invalid YAML value: {exc}") from None
    except ValueError as exc:
        raise ValueError(f"invalid YAML value: {exc}") from None
    finally:
        loader.dispose()


def parse_override(text: str) -> tuple[list[str], Any]:
    """``"a.b=3"`` -> (["a", "b"], 3). The value is YAML, so ``true``, ``0.5``, ``[1, 2]``."""
    key, sep, raw = text.partition("=")
    keys = [k.strip() for k in key.split(".")]
    if not sep or not all(keys):
        raise ConfigError("--set", text, "expected key.path=value")
    try:
        value = safe_yaml(raw) if raw.strip() else ""
    except ValueError as exc:
        raise ConfigError("--set", key.strip(), f"value: {exc}") from None
    return keys, value


def _apply(data: dict[str, Any], keys: list[str], value: Any, source: str) -> None:
    node = data
    for i, key in enumerate(keys[:-1]):
        child = node.setdefault(key, {})
        if not isinstance(child, dict):
            raise ConfigError(source, ".".join(keys[: i + 1]), "is not a mapping")
        node = child
    node[keys[-1]] = value


def _read_yaml(path: Path, source: str) -> Any:
    try:
        with path.open("rb") as handle:
            raw = handle.read(MAX_CONFIG_BYTES + 1)  # never more: /dev/zero is a "file" too
    except OSError as exc:
        raise ConfigError(source, "", f"cannot read: {exc.strerror or exc}") from exc
    if len(raw) > MAX_CONFIG_BYTES:
        raise ConfigError(source, "", f"larger than {MAX_CONFIG_BYTES} bytes; a config is a few kB")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(source, "", f"not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset {exc.start}); "
                                      "save the file as UTF-8") from None
    try:
        return safe_yaml(text)
    except ValueError as exc:
        raise ConfigError(source, "", str(exc)) from None


def load_config(path: str | Path | None = None, overrides: Sequence[str] = ()) -> Config:
    """Load ``path`` (or the default file; built-in defaults if there is none) and apply
    ``--set`` overrides. Raises :class:`ConfigError` naming the file and key."""
    resolved = Path(path) if path is not None else default_config_path()
    data: dict[str, Any] = {}
    source = "<defaults>"
    if resolved is not None:
        source = str(resolved)
        loaded = _read_yaml(resolved, source)
        if loaded is None:
            loaded = {}
        if not isinstance(loaded, dict):
            raise ConfigError(source, "", "top level must be a mapping")
        data = loaded
    for text in overrides:
        keys, value = parse_override(text)
        _apply(data, keys, value, "--set")
    data.pop("source", None)
    try:
        config = build(Config, data, source)
    except ConfigError as exc:
        # blame the override when the bad key is one that --set gave
        for text in overrides:
            key = text.partition("=")[0].strip()
            if exc.key_path == key or exc.key_path.startswith((key + ".", key + "[")):
                raise ConfigError(f"--set {text}", exc.key_path, exc.message) from None
        raise
    return dataclasses.replace(config, source=str(resolved) if resolved is not None else None)
