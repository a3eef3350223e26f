"""``huskyloc install-service``: install the navigation unit, the udev rules, the config and
the ``huskyloc`` system user (run as root; ``--dry-run`` prints what it would do).

Files: ``/etc/systemd/system/huskyloc-nav.service`` (ExecStart pointed at this huskyloc),
``/etc/udev/rules.d/99-huskyloc.rules``, ``/etc/huskyloc/huskyloc.yaml`` (only if absent: an
existing config is never overwritten). ``--root DIR`` installs under DIR instead of / (for
images and tests; no user is created then). It does not start anything: the commands to
reload udev and enable the unit are printed at the end.

Refused (exit 2, before anything is written): an ExecStart under a path the unit hides from
the service (``ProtectHome=`` hides /home, /root and /run/user, ``PrivateTmp=`` /tmp and
/var/tmp: such a unit cannot start), a destination that is a symlink (never written through),
a ``--config`` that does not load. Without ``--config`` the shipped all-simulated config is
installed, and it says so. Every file is written atomically (temporary file, fsync, rename).
"""

from __future__ import annotations

import argparse
import os
import pwd
import shlex
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

from huskyloc.config import load_config
from huskyloc.errors import HuskylocError, InputError
from huskyloc.fileio import atomic_write_text
from huskyloc.view.settings import settings_from_config
from huskyloc.view.unit import widen_unit_for_view

__all__ = ["check_exec_start", "hidden_paths", "register", "render_unit", "run"]

REPO_ROOT = Path(__file__).resolve().parents[2]
UNIT = "huskyloc-nav.service"
RULES = "99-huskyloc.rules"
USER = "huskyloc"
ETC_CONFIG = "etc/huskyloc/huskyloc.yaml"
NEXT_STEPS = ("udevadm control --reload && udevadm trigger",
              "systemctl daemon-reload",
              "systemctl enable --now huskyloc-nav.service",
              "journalctl -u huskyloc-nav -f")
#: what each sandboxing setting hides from the service (systemd.exec(5))
_HOME_DIRS = ("/home", "/root", "/run/user")
_HIDDEN_BY: dict[tuple[str, str], tuple[str, ...]] = {
    ("ProtectHome", "yes"): _HOME_DIRS, ("ProtectHome", "tmpfs"): _HOME_DIRS,
    ("PrivateTmp", "yes"): ("/tmp", "/var/tmp"),
}


def register(sub: Any, common: argparse.ArgumentParser) -> None:
    parser = sub.add_parser("install-service", parents=[common], help="install the systemd unit and udev rules",
                            description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--root", default="/", metavar="DIR", help="install under DIR (default /)")
    parser.add_argument("--dry-run", action="store_true", help="print the actions, change nothing")
    parser.add_argument("--executable", metavar="PATH",
                        help="huskyloc executable for ExecStart (default: huskyloc on PATH, else python -m huskyloc)")
    parser.add_argument("--source-dir", metavar="DIR", default=str(REPO_ROOT),
                        help="checkout holding systemd/ and config/ (default: this one)")
    parser.set_defaults(func=run)


def render_unit(template: str, exec_start: str) -> str:
    """The unit text with its ExecStart command (before the arguments) replaced."""
    lines = []
    for line in template.splitlines():
        if line.startswith("ExecStart="):
            args = line.split(" ", 1)[1] if " " in line else ""
            line = f"ExecStart={exec_start} {args}".rstrip()
        lines.append(line)
    return "\n".join(lines) + "\n"


def _exec_start(explicit: str | None) -> tuple[str, list[str]]:
    """The ExecStart command and the paths the service must be able to see to run it."""
    if explicit:
        return explicit, shlex.split(explicit)[:1]
    package_dir = str(Path(__file__).resolve().parents[1])  # the huskyloc that will run
    found = shutil.which("huskyloc")
    if found:
        return found, [found, package_dir]
    return f"{shlex.quote(sys.executable)} -m huskyloc", [sys.executable, package_dir]


def hidden_paths(unit_text: str) -> dict[str, str]:
    """``{prefix: "ProtectHome=yes"}``: the directories ``unit_text``'s sandbox hides."""
    hidden: dict[str, str] = {}
    for line in unit_text.splitlines():
        key, _, value = line.strip().partition("=")
        value = {"true": "yes", "on": "yes", "1": "yes"}.get(value.strip().lower(), value.strip().lower())
        for prefix in _HIDDEN_BY.get((key, value), ()):
            hidden[prefix] = f"{key}={value}"
    return hidden


def _visible_forms(path: str, *, local: bool) -> list[str]:
    """``path`` and, when it exists on this machine, what it resolves to and its script's
    interpreter (a console script in /opt whose venv python lives under /home fails too)."""
    forms = [path]
    if not local or not os.path.exists(path):
        return forms
    forms.append(os.path.realpath(path))
    try:
        with open(path, "rb") as handle:
            first = handle.readline(512)
    except OSError:
        return forms
    if first.startswith(b"#!"):
        words = first[2:].decode("utf-8", "replace").split()
        if words and not words[0].endswith("/env"):
            forms += [words[0], os.path.realpath(words[0])]
    return forms


def check_exec_start(paths: list[str], unit_text: str, *, local: bool = True) -> None:
    """Raise :class:`InputError` if the service could not see one of ``paths`` (the
    executable, its interpreter, the package) because the unit's sandbox hides it."""
    hidden = hidden_paths(unit_text)
    for path in paths:
        for form in _visible_forms(path, local=local):
            for prefix, setting in hidden.items():
                if form == prefix or form.startswith(prefix + "/"):
                    shown = path if form == path else f"{path} (-> {form})"
                    raise InputError(
                        f"ExecStart: {shown} is under {prefix}, which the unit's {setting} hides from "
                        f"the service (it could not start): install huskyloc outside it, e.g. "
                        f"python3 -m venv /opt/huskyloc/venv && /opt/huskyloc/venv/bin/pip install ., "
                        f"and pass --executable /opt/huskyloc/venv/bin/huskyloc")


def _write(path: Path, text: str) -> None:
    """Atomic replace; never through a symlink (it could point anywhere, as root)."""
    if path.is_symlink():
        raise InputError(f"{path}: is a symlink; refusing to write through it (remove it first)")
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, text)


def _config_notice(config_src: Path, explicit: bool) -> str | None:
    """Load the config to install (bad input: exit 2 now); a line when it is the simulated one."""
    config = load_config(config_src)
    backends = {"base": config.base.backend, "beacon": config.beacon.backend, "camera": config.camera.backend}
    if explicit:
        return None
    real = {name: b for name, b in backends.items() if b != "sim"}
    what = "the all-simulated config (base, beacon and camera: sim; nothing real moves)" if not real else \
        "the checkout's default config (" + ", ".join(f"{k}: {v}" for k, v in backends.items()) + ")"
    return (f"note   no --config given: installing {config_src}, {what}; for a robot pass "
            f"--config config/husky-a200.yaml (or husky-a300.yaml), or edit /{ETC_CONFIG}")


def run(args: argparse.Namespace) -> int:
    source = Path(args.source_dir)
    unit_src, rules_src = source / "systemd" / UNIT, source / "systemd" / RULES
    config_src = Path(args.config) if args.config else source / "config" / "huskyloc.yaml"
    for path in (unit_src, rules_src, config_src):
        if not path.is_file():
            raise InputError(f"{path}: not found (give --source-dir a huskyloc checkout, --config a config file)")
    root = Path(args.root)
    template = unit_src.read_text(encoding="utf-8")
    exec_start, needed = _exec_start(args.executable)
    check_exec_start(needed, template, local=root.resolve() == Path("/"))
    # the live view stays out of the unit (no AF_INET) unless the config the service will read
    # (the one kept in /etc, else the one installed) enables it (docs/view.md, "systemd")
    kept = root / ETC_CONFIG
    view = load_config(kept if kept.is_file() and not kept.is_symlink() else config_src).view
    unit_text = widen_unit_for_view(render_unit(template, exec_start), settings_from_config(view))
    actions: list[tuple[Path, str]] = [
        (root / "etc/systemd/system" / UNIT, unit_text),
        (root / "etc/udev/rules.d" / RULES, rules_src.read_text(encoding="utf-8")),
    ]
    config_dst = root / ETC_CONFIG
    if config_dst.exists() or config_dst.is_symlink():  # kept as it is, never written through
        print(f"keep   {config_dst} (exists)")  # noqa: T201
    else:
        notice = _config_notice(config_src, explicit=bool(args.config))
        if notice:
            print(notice, file=sys.stderr)  # noqa: T201
        actions.append((config_dst, config_src.read_text(encoding="utf-8")))
    refused = [path for path, _ in actions if path.is_symlink()]
    if refused:  # before anything is written: all or nothing
        raise InputError(f"{refused[0]}: is a symlink; refusing to write through it (remove it first)")
    for path, text in actions:
        print(f"{'would write' if args.dry_run else 'write'}  {path}")  # noqa: T201
        if not args.dry_run:
            _write(path, text)
    if root.resolve() == Path("/"):
        _ensure_user(args.dry_run)
    print("next:\n" + "\n".join(f"  {step}" for step in NEXT_STEPS))  # noqa: T201
    return 0


def _ensure_user(dry_run: bool) -> None:
    try:
        pwd.getpwnam(USER)
        print(f"keep   user {USER} (exists)")  # noqa: T201
        return
    except KeyError:
        pass
    command = ["useradd", "--system", "--user-group", "--groups", "dialout,video",
               "--home-dir", "/var/lib/huskyloc", "--shell", "/usr/sbin/nologin", USER]
    print(f"{'would run' if dry_run else 'run'}  {shlex.join(command)}")  # noqa: T201
    if dry_run:
        return
    if os.geteuid() != 0:
        raise HuskylocError("creating the huskyloc user needs root (sudo huskyloc install-service)")
    subprocess.run(command, check=True)
