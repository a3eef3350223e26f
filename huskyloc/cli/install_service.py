"""``huskyloc install-service``: install the navigation unit, the udev rules, the config and
the ``huskyloc`` system user (run as root; ``--dry-run`` prints what it would do).

Files: ``/etc/systemd/system/huskyloc-nav.service`` (ExecStart pointed at this huskyloc),
``/etc/udev/rules.d/99-huskyloc.rules``, ``/etc/huskyloc/huskyloc.yaml`` (only if absent: an
existing config is never overwritten). ``--root DIR`` installs under DIR instead of / (for
images and tests; no user is created then). It does not start anything: the commands to
reload udev and enable the unit are printed at the end.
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

from huskyloc.errors import HuskylocError, InputError

__all__ = ["register", "render_unit", "run"]

REPO_ROOT = Path(__file__).resolve().parents[2]
UNIT = "huskyloc-nav.service"
RULES = "99-huskyloc.rules"
USER = "huskyloc"
ETC_CONFIG = "etc/huskyloc/huskyloc.yaml"
NEXT_STEPS = ("udevadm control --reload && udevadm trigger",
              "systemctl daemon-reload",
              "systemctl enable --now huskyloc-nav.service",
              "journalctl -u huskyloc-nav -f")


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


def _exec_start(explicit: str | None) -> str:
    if explicit:
        return explicit
    found = shutil.which("huskyloc")
    return found if found else f"{shlex.quote(sys.executable)} -m huskyloc"


def run(args: argparse.Namespace) -> int:
    source = Path(args.source_dir)
    unit_src, rules_src = source / "systemd" / UNIT, source / "systemd" / RULES
    config_src = Path(args.config) if args.config else source / "config" / "huskyloc.yaml"
    for path in (unit_src, rules_src, config_src):
        if not path.is_file():
            raise InputError(f"{path}: not found (give --source-dir a huskyloc checkout, --config a config file)")
    root = Path(args.root)
    unit_text = render_unit(unit_src.read_text(encoding="utf-8"), _exec_start(args.executable))
    actions: list[tuple[str, Path, str | None]] = [
        ("write", root / "etc/systemd/system" / UNIT, unit_text),
        ("write", root / "etc/udev/rules.d" / RULES, rules_src.read_text(encoding="utf-8")),
    ]
    config_dst = root / ETC_CONFIG
    if config_dst.exists():
        print(f"keep   {config_dst} (exists)")  # noqa: T201
    else:
        actions.append(("write", config_dst, config_src.read_text(encoding="utf-8")))
    for _, path, text in actions:
        print(f"{'would write' if args.dry_run else 'write'}  {path}")  # noqa: T201
        if not args.dry_run and text is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text, encoding="utf-8")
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
