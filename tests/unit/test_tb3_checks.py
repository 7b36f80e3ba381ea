"""The back ends' own checks (`tb3_driver.checks`): serial port, DDS interface, options.

The decisions are fed made-up facts; the providers run against files in tmp_path and the
environment, never a device or a network.
"""

from __future__ import annotations

import stat
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest

from swarm.checks import CheckContext
from tb3_driver import checks
from tb3_driver.checks import Account


@pytest.mark.parametrize(
    ("mode", "uid", "gids", "ok"),
    [
        (0o600, 1000, {1000}, True),  # owner
        (0o060, 1000, {1000}, False),  # owner class applies even when the group could
        (0o660, 1001, {20}, True),  # group dialout
        (0o600, 1001, {20}, False),
        (0o666, 1001, {1001}, True),  # other
        (0o664, 1001, {1001}, False),  # other may read but not write
        (0o000, 0, {0}, False),  # root judged by the bits
    ],
)
def test_bits_allow_rw(mode: int, uid: int, gids: set[int], ok: bool) -> None:
    assert checks.bits_allow_rw(stat.S_IFCHR | mode, 1000, 20, uid, frozenset(gids)) is ok


def test_access_prefers_the_kernels_answer_for_this_user() -> None:
    me = Account("bob", 1001, frozenset({1001}), current=True)
    # ACLs (udev's uaccess) can open a port that the bits keep closed: trust os.access.
    ok = checks.check_port_access("/dev/x", stat.S_IFCHR | 0o600, 0, 0, me, True, ("r", "r"))
    assert ok.status == "OK"
    no = checks.check_port_access("/dev/x", stat.S_IFCHR | 0o666, 0, 0, me, False, ("root", "root"))
    assert no.status == "FAIL" and "root would bypass" not in no.detail
    in_group = checks.check_port_access(
        "/dev/x", stat.S_IFCHR | 0o660, 0, 20, me, None, ("root", "dialout")
    )
    assert in_group.fix.startswith("`sudo usermod -aG dialout bob`")


def test_each_port_failure_has_its_own_message() -> None:
    missing = checks.check_port_exists("/dev/x", None, "No such file or directory")
    who = Account("alice", 1000, frozenset({1000}), current=False)
    denied = checks.check_port_access("/dev/x", stat.S_IFCHR, 0, 20, who, None, ("root", "dialout"))
    file = checks.check_port_exists("/dev/x", stat.S_IFREG | 0o666, None)
    assert missing.status == "FAIL" and "does not exist" in missing.detail
    assert "connect the OpenCR" in missing.fix
    assert denied.status == "FAIL" and "no read/write permission" in denied.detail
    assert "by its permission bits" in denied.detail
    assert file.status == "WARN" and "not a character device" in file.detail


def test_the_port_comes_from_the_options() -> None:
    assert checks.serial_port({}) == "/dev/ttyACM0"
    assert checks.serial_port({"port": "/dev/opencr", "_swarm": "lab"}) == "/dev/opencr"


def test_firmware_through_a_probe_or_skipped_with_the_reason() -> None:
    info = SimpleNamespace(model="burger", firmware_version=4)
    ok = checks.check_firmware("/dev/opencr", lambda o: info, "", {})
    assert ok.status == "OK" and ok.detail == "/dev/opencr: model burger, firmware version 4"
    as_map = checks.check_firmware("/dev/opencr", lambda o: {"firmware_version": 3}, "", {})
    assert as_map.detail.endswith("firmware version 3")

    def refuse(options: Any) -> Any:
        raise RuntimeError(f"the OpenCR on {options['port']} runs firmware version 2")

    bad = checks.check_firmware("/dev/opencr", refuse, "", {"port": "/dev/opencr"})
    assert bad.status == "FAIL" and "firmware version 2" in bad.detail
    skipped = checks.check_firmware("/dev/x", None, "the SDK is missing", {})
    assert skipped.status == "SKIP" and "not read: the SDK is missing" in skipped.detail
    assert "swarm drive --driver serial --port /dev/x" in skipped.fix


def test_a_plain_file_is_not_probed(tmp_path: Path) -> None:
    """A port that is not usable (not a tty, here) gets no firmware probe."""
    port = tmp_path / "ttyACM0"
    port.write_bytes(b"")
    found = checks.serial_checks(CheckContext("tb3_1", "serial", {"port": str(port)}))
    assert [c.name for c in found] == ["serial port", "serial permission", "firmware"]
    assert found[0].status == "WARN"
    assert found[2].status == "SKIP" and "not usable" in found[2].detail


@pytest.mark.parametrize(
    ("value", "exists", "status", "words"),
    [
        (None, None, "WARN", "not set"),
        ("", None, "WARN", "not set"),
        ("file:///etc/cyclone.xml", False, "FAIL", "does not exist"),
        ("file:///etc/cyclone.xml", True, "OK", "file:///etc/cyclone.xml"),
        ("<CycloneDDS><Domain/></CycloneDDS>", None, "WARN", "names no NetworkInterface"),
        ('<NetworkInterface name="wlan0"/>', None, "OK", "NetworkInterface"),
    ],
)
def test_cyclonedds_uri(value: str | None, exists: bool | None, status: str, words: str) -> None:
    found = checks.check_cyclonedds_uri(value, exists)
    assert found.status == status and words in found.detail
    if status != "OK":
        assert "docs/robots.md" in found.fix


def test_dds_checks_read_the_environment(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    xml = tmp_path / "cyclone.xml"
    monkeypatch.setenv("CYCLONEDDS_URI", f"file://{xml}")
    ctx = CheckContext("tb3_1", "dds", {"namespace": "tb3_1", "stamped": True})
    opts, uri = checks.dds_checks(ctx)
    assert opts.status == "OK" and "rt/tb3_1/cmd_vel (TwistStamped)" in opts.detail
    assert uri.status == "FAIL"
    xml.write_text("<CycloneDDS/>")
    assert checks.dds_checks(ctx)[1].status == "OK"
    bad, _ = checks.dds_checks(CheckContext("tb3_1", "dds", {"domain": 999}))
    assert bad.status == "FAIL" and "domain" in bad.detail


def test_zenoh_ros2_checks_name_the_key() -> None:
    (ok,) = checks.zenoh_ros2_checks(CheckContext("tb3_1", "zenoh-ros2", {"namespace": "tb3_1"}))
    assert ok.status == "OK" and "tb3_1/cmd_vel" in ok.detail
    (bad,) = checks.zenoh_ros2_checks(CheckContext("tb3_1", "zenoh-ros2", {"speed": 1}))
    assert bad.status == "FAIL" and "speed" in bad.detail
