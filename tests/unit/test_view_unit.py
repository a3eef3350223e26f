"""The installed unit opens IP sockets only for a configured live view, and only as wide as its host."""

from __future__ import annotations

from pathlib import Path

from huskyloc.view.settings import ViewSettings
from huskyloc.view.unit import widen_unit_for_view

REPO = Path(__file__).resolve().parents[2]
UNIT = (REPO / "systemd" / "huskyloc-nav.service").read_text(encoding="utf-8")


def directives(text: str, key: str) -> list[str]:
    return [line.split("=", 1)[1] for line in text.splitlines() if line.startswith(key + "=")]


def test_view_off_leaves_the_unit_as_shipped() -> None:
    assert widen_unit_for_view(UNIT, ViewSettings(enabled=False, record=True)) == UNIT
    assert directives(UNIT, "RestrictAddressFamilies") == ["AF_UNIX AF_CAN AF_NETLINK"]
    assert directives(UNIT, "IPAddressDeny") == ["any"] and directives(UNIT, "IPAddressAllow") == []


def test_loopback_view_allows_inet_from_localhost_only() -> None:
    text = widen_unit_for_view(UNIT, ViewSettings(enabled=True, host="127.0.0.1", port=8765))
    assert directives(text, "RestrictAddressFamilies") == ["AF_UNIX AF_CAN AF_NETLINK AF_INET AF_INET6"]
    assert directives(text, "IPAddressDeny") == ["any"] and directives(text, "IPAddressAllow") == ["localhost"]
    assert widen_unit_for_view(text, ViewSettings(enabled=True)) == text  # applying it twice changes nothing


def test_a_network_host_allows_any_address() -> None:
    text = widen_unit_for_view(UNIT, ViewSettings(enabled=True, host="0.0.0.0", port=9000))
    assert directives(text, "IPAddressAllow") == ["any"]
    assert "0.0.0.0:9000" in text


def test_install_service_widens_the_unit_only_for_a_config_with_the_view_on(tmp_path: Path) -> None:
    import shutil

    from huskyloc.cli import main

    executable = shutil.which("true") or "/bin/true"
    plain = tmp_path / "plain"
    assert main(["install-service", "--root", str(plain), "--executable", executable]) == 0
    unit = (plain / "etc/systemd/system/huskyloc-nav.service").read_text()
    assert directives(unit, "RestrictAddressFamilies") == ["AF_UNIX AF_CAN AF_NETLINK"]
    config = tmp_path / "view.yaml"
    config.write_text((REPO / "config" / "husky-a200.yaml").read_text() + "\nview:\n  enabled: true\n  port: 9100\n")
    viewed = tmp_path / "viewed"
    assert main(["install-service", "--root", str(viewed), "--executable", executable, "--config", str(config)]) == 0
    unit = (viewed / "etc/systemd/system/huskyloc-nav.service").read_text()
    assert directives(unit, "RestrictAddressFamilies") == ["AF_UNIX AF_CAN AF_NETLINK AF_INET AF_INET6"]
    assert directives(unit, "IPAddressAllow") == ["localhost"]
    # the config kept in /etc decides on a reinstall, not the one passed again
    assert main(["install-service", "--root", str(viewed), "--executable", executable]) == 0
    assert "AF_INET" in (viewed / "etc/systemd/system/huskyloc-nav.service").read_text()
