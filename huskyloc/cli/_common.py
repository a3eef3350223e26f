"""Helpers shared by verb modules: the config, argument types with readable errors, output
paths checked before any work starts, and plain-text help from docstrings."""

from __future__ import annotations

import argparse
import os
import re
from pathlib import Path

from huskyloc.config import Config, load_config
from huskyloc.errors import InputError
from huskyloc.view.settings import view_overrides

__all__ = ["check_output_dir", "check_output_file", "config_from_args", "non_negative_int", "plain_text",
           "positive_float", "positive_int"]


def config_from_args(args: argparse.Namespace) -> Config:
    """The config named by ``--config``/``--set`` (and ``--view``, on the verbs that have it;
    raises ConfigError, exit 2)."""
    return load_config(args.config, [*args.overrides, *view_overrides(args)])


# argparse's message for a type that raises ValueError is "invalid <function name> value";
# raising ArgumentTypeError gives ours instead
def _int_at_least(text: str, minimum: int, expected: str) -> int:
    """``text`` as an integer >= ``minimum``; ``expected`` names the kind in the error."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}") from None
    if value < minimum:
        raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}")
    return value


def positive_int(text: str) -> int:
    """An integer > 0 (``--samples 10``)."""
    return _int_at_least(text, 1, "a positive integer")


def non_negative_int(text: str) -> int:
    """An integer >= 0 (``--limit 0`` = no limit)."""
    return _int_at_least(text, 0, "an integer >= 0")


def positive_float(text: str) -> float:
    """A finite number > 0 (``--duration 60``)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}") from None
    if not 0.0 < value < float("inf"):  # also refuses nan and inf
        raise argparse.ArgumentTypeError(f"expected a positive finite number, got {text!r}")
    return value


def _first_existing(path: Path) -> Path:
    probe = path
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    return probe


def _check_ancestor(path: Path, flag: str) -> None:
    """The nearest existing ancestor of ``path`` must be a writable directory (then every
    missing folder below it can be made)."""
    # an existing output directory is written into; an existing file is replaced in its folder
    ancestor = _first_existing(path if path.is_dir() else path.parent)
    if not ancestor.is_dir():
        raise InputError(f"{flag} {path}: {ancestor} is a file, not a directory")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise InputError(f"{flag} {path}: {ancestor} is not writable")


def check_output_file(path: str | Path, flag: str, *, make_parents: bool = True) -> Path:
    """An output file named on the command line, checked before any work: not a directory,
    not under a file, its folder writable; missing parent folders are made (what a user who
    writes ``--json results/e.json`` expects). Raises InputError (exit 2)."""
    out = Path(path)
    if str(path) == "" or out.is_dir() or str(path).endswith(os.sep):
        raise InputError(f"{flag} {path}: is a directory; give a file name")
    _check_ancestor(out, flag)
    if out.exists() and not os.access(out, os.W_OK):
        raise InputError(f"{flag} {path}: exists and is not writable")
    if make_parents:
        out.parent.mkdir(parents=True, exist_ok=True)
    return out


def check_output_dir(path: str | Path, flag: str, *, overwrite: bool = False) -> Path:
    """An output directory named on the command line, checked (not made) before any work: not
    a file, not under a file, writable, and either absent, empty, or ``overwrite`` given.
    Raises InputError (exit 2)."""
    out = Path(path)
    if str(path) == "":
        raise InputError(f"{flag}: give a directory")
    if out.exists() and not out.is_dir():
        raise InputError(f"{flag} {path}: is a file, not a directory")
    _check_ancestor(out, flag)
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        raise InputError(f"{flag} {path}: already holds files (a previous run?); "
                         "choose another directory or add --overwrite")
    return out


_ROLE = re.compile(r":[a-z]+(?::[a-z]+)?:`~?([^`]+)`")  # :mod:`x`, :py:func:`~a.b` -> x, a.b
_LITERAL = re.compile(r"``([^`]+)``")


def plain_text(doc: str | None) -> str | None:
    """A docstring as ``--help`` shows it: reStructuredText roles and literals reduced to their
    text (``x`` -> x, :mod:`a.b` -> a.b)."""
    if doc is None:
        return None
    return _LITERAL.sub(r"\1", _ROLE.sub(r"\1", doc)).strip()
