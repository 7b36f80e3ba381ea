"""`swarm doctor`: the pure decisions, and the command on broken set-ups (no network here).

The permission case does not rely on os.access, which always says yes to root (CI runs as
root): a root or `--user` check is judged on the mode bits and ownership, which
`bits_allow_rw` decides and which a chmod 000 file exercises for real.
"""

from __future__ import annotations

import os
import socket
import stat
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest
import typer
from typer.testing import CliRunner

from swarm import doctor
from swarm.doctor import Account, Check, Requirement

SWARM = """
name = "lab"
[[robots]]
name = "tb3_1"
driver = "serial"
driver_options = {{ port = "{port}" }}
[[robots]]
name = "tb3_2"
[graph]
edges = [["tb3_1", "tb3_2"]]
informed = ["tb3_1"]
"""


def app() -> typer.Typer:
    a = typer.Typer()
    doctor.register(a)
    a.command("noop")(lambda: None)  # keeps typer from collapsing to a single command
    return a


def run(*args: str) -> Any:
    return CliRunner().invoke(app(), ["doctor", *args])


def swarm_file(tmp_path: Path, port: Path) -> Path:
    f = tmp_path / "swarm.toml"
    f.write_text(SWARM.format(port=port))
    return f


def line_of(output: str, name: str) -> str:
    """The report line of one check: the name stands in the column after the status."""
    return next(line for line in output.splitlines() if line[6:].startswith(f"{name} "))


# --- the command on broken set-ups -------------------------------------------------------


def test_missing_serial_device(tmp_path: Path) -> None:
    port = tmp_path / "ttyACM7"
    res = run("--config", str(swarm_file(tmp_path, port)), "--robot", "tb3_1")
    assert res.exit_code == 1, res.output
    line = line_of(res.output, "serial port")
    assert line.startswith("FAIL") and f"{port} does not exist" in line
    assert "fix: connect the OpenCR" in res.output
    assert line_of(res.output, "firmware").startswith("SKIP")


def test_wrong_permission_on_the_port(tmp_path: Path) -> None:
    port = tmp_path / "ttyACM0"
    port.write_bytes(b"")
    port.chmod(0)
    res = run("--config", str(swarm_file(tmp_path, port)), "--robot", "tb3_1")
    assert res.exit_code == 1, res.output
    line = line_of(res.output, "serial permission")
    assert line.startswith("FAIL") and "no read/write permission" in line
    assert "mode 0000" in line
    assert "usermod -aG dialout" in res.output
    # Not a tty either: reported, but only as a warning.
    assert line_of(res.output, "serial port").startswith("WARN")


def test_permission_for_another_account(tmp_path: Path) -> None:
    """`--user nobody`: a root-owned 0660 file is closed to it, a 0666 one is open."""
    pytest.importorskip("pwd").getpwnam("nobody")
    port = tmp_path / "ttyACM0"
    port.write_bytes(b"")
    os.chown(port, os.geteuid(), os.getegid())
    port.chmod(0o660)
    cfg = str(swarm_file(tmp_path, port))
    closed = run("--config", cfg, "--robot", "tb3_1", "--user", "nobody")
    assert "no read/write permission" in line_of(closed.output, "serial permission")
    port.chmod(0o666)
    opened = run("--config", cfg, "--robot", "tb3_1", "--user", "nobody")
    assert line_of(opened.output, "serial permission").startswith("OK")
    ghost = run("--config", cfg, "--robot", "tb3_1", "--user", "no-such-user-here")
    assert ghost.exit_code == 1
    assert "no account named 'no-such-user-here'" in line_of(ghost.output, "serial permission")


def test_invalid_swarm_file(tmp_path: Path) -> None:
    bad = tmp_path / "swarm.toml"
    bad.write_text('name = "lab"\n[[robots]]\nname = "tb3_1"\n[graph]\ninformed = ["tb3_9"]\n')
    res = run("--config", str(bad), "--robot", "tb3_1")
    assert res.exit_code == 1
    assert line_of(res.output, "swarm file").startswith("FAIL  swarm file")
    assert "invalid swarm file" in res.output
    assert "graph" in res.output  # the loader's own message names the field
    assert f"swarm check-config {bad}" in res.output


def test_robot_not_in_the_file_and_unknown_driver(tmp_path: Path) -> None:
    cfg = swarm_file(tmp_path, tmp_path / "p")
    res = run("--config", str(cfg), "--robot", "tb3_9")
    assert res.exit_code == 1
    assert "robot 'tb3_9' is not in the swarm file" in line_of(res.output, "robot")
    cfg.write_text(cfg.read_text().replace('driver = "serial"', 'driver = "warp"'))
    res = run("--config", str(cfg), "--robot", "tb3_1")
    assert "no back end named 'warp'" in line_of(res.output, "driver")


def test_a_healthy_simulated_robot_passes(tmp_path: Path) -> None:
    res = run("--config", str(swarm_file(tmp_path, tmp_path / "p")), "--robot", "tb3_2")
    assert res.exit_code == 0, res.output
    assert "serial port" not in res.output  # the sim driver has no port
    assert line_of(res.output, "driver").startswith("OK")
    assert "clock offset" in res.output and "not measured" in res.output
    assert res.output.rstrip().endswith("all checks passed")


def test_each_failure_has_its_own_message(tmp_path: Path) -> None:
    missing = doctor.check_port_exists("/dev/x", None, "No such file or directory")
    who = Account("alice", 1000, frozenset({1000}), current=False)
    denied = doctor.check_port_access("/dev/x", stat.S_IFCHR, 0, 20, who, None, ("root", "dialout"))
    refused = doctor.check_endpoint("tcp/127.0.0.1:1", ConnectionRefusedError(), 1.0)
    invalid = run("--config", str(tmp_path / "none.toml"))
    details = [missing.detail, denied.detail, refused.detail, line_of(invalid.output, "swarm file")]
    keys = ["does not exist", "no read/write permission", "connection refused", "invalid swarm"]
    for i, key in enumerate(keys):
        assert key in details[i]
        assert all(key not in d for j, d in enumerate(details) if j != i)


# --- the pure decisions ------------------------------------------------------------------

R, W = stat.S_IRUSR | stat.S_IWUSR, stat.S_IRGRP | stat.S_IWGRP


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
    assert doctor.bits_allow_rw(stat.S_IFCHR | mode, 1000, 20, uid, frozenset(gids)) is ok


def test_access_prefers_the_kernels_answer_for_this_user() -> None:
    me = Account("bob", 1001, frozenset({1001}), current=True)
    # ACLs (udev's uaccess) can open a port that the bits keep closed: trust os.access.
    ok = doctor.check_port_access("/dev/x", stat.S_IFCHR | 0o600, 0, 0, me, True, ("r", "r"))
    assert ok.status == "OK"
    no = doctor.check_port_access("/dev/x", stat.S_IFCHR | 0o666, 0, 0, me, False, ("root", "root"))
    assert no.status == "FAIL" and "root would bypass" not in no.detail
    in_group = doctor.check_port_access(
        "/dev/x", stat.S_IFCHR | 0o660, 0, 20, me, None, ("root", "dialout")
    )
    assert in_group.fix.startswith("`sudo usermod -aG dialout bob`")


@pytest.mark.parametrize(
    ("text", "parsed"),
    [
        ("tcp/127.0.0.1:7447", ("tcp", "127.0.0.1", 7447)),
        ("tls/mocap-pc.local:7447", ("tls", "mocap-pc.local", 7447)),
        ("tcp/[::1]:7447", ("tcp", "::1", 7447)),
        ("tcp/127.0.0.1:7447#iface=eth0", ("tcp", "127.0.0.1", 7447)),
        ("udp/10.0.0.1:7447?rel=0", ("udp", "10.0.0.1", 7447)),
        ("tcp/127.0.0.1", None),
        ("127.0.0.1:7447", None),
        ("tcp/:7447", None),
    ],
)
def test_parse_endpoint(text: str, parsed: tuple[str, str, int] | None) -> None:
    ep = doctor.parse_endpoint(text)
    assert (None if ep is None else (ep.protocol, ep.host, ep.port)) == parsed


def test_endpoint_errors_each_say_what_to_do() -> None:
    gai = doctor.check_endpoint("tcp/nope.invalid:1", socket.gaierror(-2, "Name unknown"), 1.0)
    assert "does not resolve" in gai.detail and "/etc/hosts" in gai.fix
    slow = doctor.check_endpoint("tcp/127.0.0.1:1", TimeoutError(), 0.5)
    assert "no answer within 0.5 s" in slow.detail and "firewall" in slow.fix
    refused = doctor.check_endpoint("tcp/127.0.0.1:1", ConnectionRefusedError(), 1.0)
    assert "swarm-router" in refused.fix
    assert doctor.check_endpoint("tcp/127.0.0.1:1", None, 1.0).status == "OK"


def test_clock_offset_is_reported_not_invented() -> None:
    (off,) = doctor.check_clock({}, 0)
    assert off.status == "SKIP" and "not measured" in off.detail
    (quiet,) = doctor.check_clock({}, 2.0)
    assert quiet.status == "SKIP" and "no other member's status heard in 2 s" in quiet.detail
    far, near = doctor.check_clock({"tb3_2": [0.004, 0.0012, 0.002], "leader": [0.31, 0.2]}, 2)
    assert far.status == "WARN" and "leader" in far.detail and "+200.0 ms" in far.detail
    assert near.status == "OK" and "+1.2 ms" in near.detail and "3 messages" in near.detail


def test_requirements_from_metadata() -> None:
    reqs = doctor.parse_requirements(
        [
            "eclipse-zenoh<2,>=1.10",
            'dynamixel-sdk>=4.1; extra == "serial"',
            "typer[all]>=0.12",
            "swarm-formation[dds,serial]; extra == 'all'",
            'pywin32>=1; sys_platform == "win32"',
        ]
    )
    assert reqs == [
        Requirement("eclipse-zenoh", "<2,>=1.10", None),
        Requirement("dynamixel-sdk", ">=4.1", "serial"),
        Requirement("typer", ">=0.12", None),
    ]


def test_package_verdicts() -> None:
    zen = Requirement("eclipse-zenoh", "<2,>=1.10", None)
    assert doctor.check_package(zen, "1.10.2", None).status == "OK"
    old = doctor.check_package(zen, "0.11.0", None)
    assert old.status == "FAIL" and "pip install 'eclipse-zenoh<2,>=1.10'" in old.fix
    assert doctor.check_package(zen, None, None).status == "FAIL"
    dxl = Requirement("dynamixel-sdk", ">=4.1", "serial")
    assert doctor.check_package(dxl, None, None).status == "SKIP"
    needed = doctor.check_package(dxl, None, "serial")
    assert needed.status == "FAIL" and "swarm-formation[serial]" in needed.fix
    assert doctor.check_python((3, 10, 4), ">=3.11").status == "FAIL"
    assert doctor.check_python((3, 11, 7), ">=3.11").status == "OK"


def test_the_machine_has_what_the_project_requires() -> None:
    checks = doctor.package_checks(None)
    names = {c.name for c in checks}
    assert {"python", "eclipse-zenoh", "numpy", "pydantic", "msgpack", "typer"} <= names
    assert {"dynamixel-sdk", "cyclonedds"} <= names  # optional, reported either way
    assert all(c.status in ("OK", "SKIP") for c in checks), doctor.format_report(checks)


def test_firmware_through_a_probe_or_skipped_with_the_reason() -> None:
    info = SimpleNamespace(model="burger", firmware_version=4)
    ok = doctor.check_firmware("/dev/opencr", lambda o: info, "", {})
    assert ok.status == "OK" and ok.detail == "/dev/opencr: model burger, firmware version 4"
    as_map = doctor.check_firmware("/dev/opencr", lambda o: {"firmware_version": 3}, "", {})
    assert as_map.detail.endswith("firmware version 3")

    def refuse(options: Any) -> Any:
        raise RuntimeError(f"the OpenCR on {options['port']} runs firmware version 2")

    bad = doctor.check_firmware("/dev/opencr", refuse, "", {"port": "/dev/opencr"})
    assert bad.status == "FAIL" and "firmware version 2" in bad.detail
    skipped = doctor.firmware_check("sim", "/dev/x", {})
    assert skipped.status == "SKIP" and "no probe()" in skipped.detail
    assert "swarm drive --driver serial" in skipped.fix


def test_report_format_and_exit_code() -> None:
    checks = [
        Check("python", "OK", "3.11.7"),
        Check("swarm file", "FAIL", "invalid swarm file:\nline two", "fix it"),
        Check("clock offset", "SKIP", "not measured"),
    ]
    text = doctor.format_report(checks)
    lines = text.splitlines()
    assert lines[0] == "OK    python        3.11.7"
    assert lines[1] == "FAIL  swarm file    invalid swarm file:"
    assert lines[2].strip() == "line two" and lines[3].strip() == "fix: fix it"
    assert lines[-1] == "1 check(s) failed"
    assert doctor.exit_code(checks) == 1
    assert doctor.exit_code(checks[:1]) == 0
