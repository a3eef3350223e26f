"""A seeded config fuzz: mutations of the shipped config, each one wrong by construction (or
harmless, like a deleted key), loaded through the real loader from a file on disk.

Pass: every wrong one is a :class:`ConfigError` naming the mutated key (or the file, for text
that is not a YAML mapping), every harmless one loads; nothing else is raised, nothing hangs.
"""

from __future__ import annotations

import dataclasses
import random
import typing
from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal

import pytest
import yaml

from huskyloc.config import Config, load_config
from huskyloc.errors import ConfigError

SEED = 20261216
MUTATIONS = 400
BASE_TEXT = Path("config/huskyloc.yaml").read_text(encoding="utf-8")


def _leaves(cls: type = Config, prefix: tuple[str, ...] = ()) -> dict[tuple[str, ...], tuple[Any, Any]]:
    """key path -> (type, field metadata) of every leaf; sections map to (the dataclass, {})."""
    hints = typing.get_type_hints(cls)
    out: dict[tuple[str, ...], tuple[Any, Any]] = {}
    for f in dataclasses.fields(cls):
        if f.name == "source":
            continue
        tp, path = hints[f.name], (*prefix, f.name)
        out[path] = (tp, f.metadata)
        if dataclasses.is_dataclass(tp):
            out.update(_leaves(typing.cast(type, tp), path))
    return out


LEAVES = _leaves()


def _options(tp: Any) -> tuple[Any, ...]:
    return tuple(a for a in typing.get_args(tp) if a is not type(None)) if typing.get_origin(tp) in (
        typing.Union, __import__("types").UnionType) else (tp,)


def _optional(tp: Any) -> bool:
    return type(None) in typing.get_args(tp)


def _wrong_values(tp: Any, meta: Any, rng: random.Random) -> list[Any]:
    """Values that no field of type ``tp`` with range ``meta`` may accept."""
    options = _options(tp)
    kind = options[0]
    wrong: list[Any] = [{"x": 1}]  # a mapping is never a leaf value
    if not _optional(tp):
        wrong.append(None)
    if dataclasses.is_dataclass(kind):
        return [[1, 2], "text", 3, True]
    if typing.get_origin(kind) is Literal:
        return [*wrong, "no-such-choice", 3, [kind.__args__[0]]]
    if kind is bool:
        return [*wrong, 1, "true", 0.5, []]
    if kind is str:
        return [*wrong, "", "   ", "a\0b", 3, 1.5, True, ["a"]]
    if typing.get_origin(kind) is tuple:
        args = typing.get_args(kind)
        n = 1 if len(args) == 2 and args[1] is Ellipsis else len(args)
        good = [0.0] * n if args[0] is float else ["x"] * n
        bad_item = [float("nan"), float("inf"), "x", None, [1]] if args[0] is float else ["", 3, None]
        at = rng.randrange(n)
        out = [*wrong, "text", 3, [*good[:at], rng.choice(bad_item), *good[at + 1:]]]
        if not (len(args) == 2 and args[1] is Ellipsis):
            out += [good + good[:1], good[:-1]]  # wrong lengths
        return out
    if kind in (int, float):
        out = [*wrong, float("nan"), float("inf"), float("-inf"), 1e300, -1e300, 10**40, -(10**40), "abc", "1",
               True, [1], ""]
        if kind is int:
            out += [1.5]
        return out
    raise AssertionError(f"no mutations for {tp!r}")


def _set(data: dict[str, Any], path: tuple[str, ...], value: Any) -> None:
    node = data
    for key in path[:-1]:
        node = node.setdefault(key, {})
    node[path[-1]] = value


def _delete(data: dict[str, Any], path: tuple[str, ...]) -> bool:
    node: Any = data
    for key in path[:-1]:
        node = node.get(key)
        if not isinstance(node, dict):
            return False
    return node.pop(path[-1], None) is not None


Outcome = tuple[str, Callable[[ConfigError | None], bool]]


def _mutate(rng: random.Random, tmp: Path, i: int) -> tuple[Path, str, Callable[[ConfigError | None], bool]]:
    """(file, description, check of the outcome)."""
    data: dict[str, Any] = yaml.safe_load(BASE_TEXT)
    path = rng.choice(sorted(LEAVES))
    dotted = ".".join(path)
    kind = rng.random()
    file = tmp / f"m{i}.yaml"

    def names(key: str) -> Callable[[ConfigError | None], bool]:
        return lambda exc: exc is not None and exc.key_path.startswith(key) and str(file) in str(exc)

    def names_file(exc: ConfigError | None) -> bool:
        return exc is not None and exc.source == str(file) and "\n" not in str(exc)

    if kind < 0.10:  # a deleted key: the default comes back
        _delete(data, path)
        file.write_text(yaml.safe_dump(data))
        return file, f"delete {dotted}", lambda exc: exc is None
    if kind < 0.20:  # an unknown key beside a known one
        parent = path[:-1]
        bogus = rng.choice(["uri", "timeout", "Url", "max_speed", "x" * 40, "seed_"])
        _set(data, (*parent, bogus), 1)
        key = ".".join((*parent, bogus))
        file.write_text(yaml.safe_dump(data))
        return file, f"unknown {key}", names(key)
    if kind < 0.75:  # a wrong value
        tp, meta = LEAVES[path]
        value = rng.choice(_wrong_values(tp, meta, rng))
        _set(data, path, value)
        try:
            file.write_text(yaml.safe_dump(data, allow_unicode=True))
        except yaml.YAMLError:  # safe_dump cannot write this value; write the repr instead
            file.write_text(BASE_TEXT + f"\n# {value!r}\n")
            return file, f"{dotted}: undumpable", lambda exc: exc is None
        return file, f"{dotted} = {value!r}", names(dotted)
    text = BASE_TEXT.encode()
    if kind < 0.83:  # bytes that are not UTF-8, anywhere
        at = rng.randrange(len(text))
        file.write_bytes(text[:at] + rng.choice([b"\xff", b"\xe9", b"\xc3\x28", b"\x80\x80"]) + text[at:])
        return file, f"non-UTF-8 at {at}", lambda exc: names_file(exc) and "not UTF-8" in str(exc)
    if kind < 0.91:  # a YAML syntax error
        lines = BASE_TEXT.splitlines()
        at = rng.randrange(len(lines))
        broken = rng.choice(["key: [unclosed", "\tindented: tab", "a: b: c", "- list\nmapping: 1", "{", "]: x",
                             "  - : :", "&a *b", "!!python/object:os.system {}"])
        file.write_text("\n".join([*lines[:at], broken, *lines[at:]]))
        # some insertions are still valid YAML (a comment line, a block that closes): then the
        # schema must catch it; either way a ConfigError naming the file
        return file, f"syntax {broken!r} at line {at}", names_file
    if kind < 0.96:  # a structure that is not a mapping, or a mapping where a leaf belongs
        text_choice = rng.choice(["[1, 2, 3]\n", "just a string\n", "42\n", "- a\n- b\n", "base: [1]\n",
                                  "beacon: null\nbase:\n  a200: []\n", "nav:\n  fused: 3\n"])
        file.write_text(text_choice)
        return file, f"structure {text_choice!r}", names_file
    # alias bombs of several shapes
    width, depth = rng.choice([(9, 9), (2, 40), (10, 6), (30, 4)])
    lines = ["l0: &l0 [" + ", ".join(["lol"] * width) + "]"]
    lines += [f"l{d}: &l{d} [" + ", ".join([f"*l{d - 1}"] * width) + "]" for d in range(1, depth)]
    lines.append(f"localiser:\n  providers: *l{depth - 1}")
    file.write_text("\n".join(lines) + "\n")
    return file, f"alias bomb {width}x{depth}", names_file


@pytest.mark.timeout(300)
def test_config_fuzz(tmp_path: Path) -> None:
    rng = random.Random(SEED)
    failures: list[str] = []
    kinds: dict[str, int] = {}
    for i in range(MUTATIONS):
        file, what, ok = _mutate(rng, tmp_path, i)
        kinds[what.split()[0]] = kinds.get(what.split()[0], 0) + 1
        error: ConfigError | None = None
        try:
            load_config(file)
        except ConfigError as exc:
            error = exc
        except Exception as exc:  # a traceback in the CLI: the bug this test is for
            failures.append(f"{what}: {type(exc).__name__}: {exc}")
            continue
        if not ok(error):
            failures.append(f"{what}: {'accepted' if error is None else f'wrong error: {error}'}")
    assert not failures, f"{len(failures)} of {MUTATIONS}:\n" + "\n".join(failures[:40])
    assert len(kinds) >= 8  # every kind of mutation was drawn
