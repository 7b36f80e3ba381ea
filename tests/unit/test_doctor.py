"""`swarm doctor`: the pure decisions, and the command on broken set-ups (no network here).

The serial robot's checks come from tb3_driver through the `swarm.doctor` entry point, so
the command tests here also show that a back end's checks reach the report (their pure
decisions are tested in test_tb3_checks.py). The permission case does not rely on
os.access, which always says yes to root (CI runs as root): a root or `--user` check is
judged on the mode bits and ownership, which a chmod 000 file exercises for real.
"""

from __future__ import annotations

import os
import socket
from importlib.metadata import EntryPoint
from pathlib import Path
from typing import Any

import pytest
import typer
from typer.testing import CliRunner

from doctor import checks, machine
from doctor.checks import Requirement
from doctor.cli import register
from swarm.checks import Check, CheckContext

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
    register(a)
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
    refused = checks.check_endpoint("tcp/127.0.0.1:1", ConnectionRefusedError(), 1.0)
    gai = checks.check_endpoint("tcp/x.invalid:1", socket.gaierror(-2, "Name unknown"), 1.0)
    no_driver = checks.check_driver("warp", None, ["sim"], None)
    invalid = run("--config", str(tmp_path / "none.toml"))
    details = [refused.detail, gai.detail, no_driver.detail, line_of(invalid.output, "swarm file")]
    keys = ["connection refused", "does not resolve", "no back end named", "invalid swarm"]
    for i, key in enumerate(keys):
        assert key in details[i]
        assert all(key not in d for j, d in enumerate(details) if j != i)


# --- a back end's own checks, through the entry point ------------------------------------


def fake_entry_points(monkeypatch: pytest.MonkeyPatch, *eps: EntryPoint) -> None:
    real = machine.entry_points

    def entry_points(*, group: str) -> Any:
        if group == machine.CHECKS_GROUP:
            return list(eps)
        return real(group=group)

    monkeypatch.setattr(machine, "entry_points", entry_points)


def contributed(ctx: CheckContext) -> list[Check]:
    return [Check("warp coil", "WARN", f"{ctx.robot}: coil at {ctx.options['coil']}", "cool")]


def broken(ctx: CheckContext) -> list[Check]:
    raise RuntimeError("the coil probe fell over")


def test_a_back_ends_checks_run_for_its_robot_only(monkeypatch: pytest.MonkeyPatch) -> None:
    here = f"{__name__}:contributed"
    fake_entry_points(
        monkeypatch,
        EntryPoint("warp", here, machine.CHECKS_GROUP),
        EntryPoint("sim", f"{__name__}:broken", machine.CHECKS_GROUP),
    )
    found = machine.back_end_checks(CheckContext("tb3_1", "warp", {"coil": "9 K"}))
    assert found == [Check("warp coil", "WARN", "tb3_1: coil at 9 K", "cool")]
    assert machine.back_end_checks(CheckContext("tb3_1", "dds", {})) == []


def test_a_broken_contribution_is_a_failure_that_names_it(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    fake_entry_points(
        monkeypatch,
        EntryPoint("warp", f"{__name__}:broken", machine.CHECKS_GROUP),
        EntryPoint("warp", "no_such_module_here:checks", machine.CHECKS_GROUP),
    )
    raised, missing = machine.back_end_checks(CheckContext("tb3_1", "warp", {}))
    assert raised.status == "FAIL" and f"{__name__}:broken" in raised.detail
    assert "RuntimeError: the coil probe fell over" in raised.detail
    assert missing.status == "FAIL" and "no_such_module_here:checks" in missing.detail
    assert "ModuleNotFoundError" in missing.detail


def test_the_installed_back_ends_contribute_their_checks() -> None:
    """The distribution's own entry points: serial, dds and zenoh-ros2 each have checks."""
    from importlib.metadata import entry_points

    names = {ep.name for ep in entry_points(group=machine.CHECKS_GROUP)}
    drivers = {ep.name for ep in entry_points(group=machine.DRIVERS_GROUP)}
    assert {"serial", "dds", "zenoh-ros2"} <= names <= drivers
    (opts,) = machine.back_end_checks(CheckContext("tb3_1", "zenoh-ros2", {"flavour": "warp"}))
    assert opts.name == "zenoh-ros2 options" and opts.status == "FAIL"
    assert "flavour" in opts.detail


# --- the pure decisions ------------------------------------------------------------------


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
    ep = checks.parse_endpoint(text)
    assert (None if ep is None else (ep.protocol, ep.host, ep.port)) == parsed


def test_endpoint_errors_each_say_what_to_do() -> None:
    gai = checks.check_endpoint("tcp/nope.invalid:1", socket.gaierror(-2, "Name unknown"), 1.0)
    assert "does not resolve" in gai.detail and "/etc/hosts" in gai.fix
    slow = checks.check_endpoint("tcp/127.0.0.1:1", TimeoutError(), 0.5)
    assert "no answer within 0.5 s" in slow.detail and "firewall" in slow.fix
    refused = checks.check_endpoint("tcp/127.0.0.1:1", ConnectionRefusedError(), 1.0)
    assert "swarm-router" in refused.fix
    assert checks.check_endpoint("tcp/127.0.0.1:1", None, 1.0).status == "OK"


def test_clock_offset_is_reported_not_invented() -> None:
    (off,) = checks.check_clock({}, 0)
    assert off.status == "SKIP" and "not measured" in off.detail
    (quiet,) = checks.check_clock({}, 2.0)
    assert quiet.status == "SKIP" and "no other member's status heard in 2 s" in quiet.detail
    far, near = checks.check_clock({"tb3_2": [0.004, 0.0012, 0.002], "leader": [0.31, 0.2]}, 2)
    assert far.status == "WARN" and "leader" in far.detail and "+200.0 ms" in far.detail
    assert near.status == "OK" and "+1.2 ms" in near.detail and "3 messages" in near.detail


def test_requirements_from_metadata() -> None:
    reqs = checks.parse_requirements(
        [
            "eclipse-zenoh<2,>=1.10",
            'dynamixel-sdk>=4.1; extra == "serial"',
            "typer[all]>=0.12",
            "swarm-formation[dds,serial]; extra == 'all'",
            'pywin32>=1; sys_platform == "win32"',
            'tomli>=2; python_version < "3.0"',
            'pytest>=8; extra == "dev"',
            'pyserial>=3.5; extra == "serial" and sys_platform == "win32"',
            "not a requirement ((",
        ],
        extras=["serial", "dds", "dev", "all"],
    )
    assert reqs == [
        Requirement("eclipse-zenoh", "<2,>=1.10", None),
        Requirement("dynamixel-sdk", ">=4.1", "serial"),
        Requirement("typer", ">=0.12", None),
        Requirement("pytest", ">=8", "dev"),
    ]
    # A platform marker that holds here makes a core requirement of this machine.
    (here,) = checks.parse_requirements(['numpy>=1.26; python_version >= "3"'])
    assert here == Requirement("numpy", ">=1.26", None)
    # An extra the distribution does not declare: no extra to give it to, so not checked.
    assert checks.parse_requirements(['mcap>=1; extra == "record"'], extras=["dev"]) == []


def test_package_verdicts() -> None:
    zen = Requirement("eclipse-zenoh", "<2,>=1.10", None)
    assert checks.check_package(zen, "1.10.2", None).status == "OK"
    old = checks.check_package(zen, "0.11.0", None)
    assert old.status == "FAIL" and "pip install 'eclipse-zenoh<2,>=1.10'" in old.fix
    assert checks.check_package(zen, None, None).status == "FAIL"
    assert checks.check_package(zen, "not-a-version", None).status == "FAIL"
    dxl = Requirement("dynamixel-sdk", ">=4.1", "serial")
    assert checks.check_package(dxl, None, None).status == "SKIP"
    needed = checks.check_package(dxl, None, "serial")
    assert needed.status == "FAIL" and "swarm-formation[serial]" in needed.fix
    assert checks.check_python((3, 10, 4), ">=3.11").status == "FAIL"
    assert checks.check_python((3, 11, 7), ">=3.11").status == "OK"
    assert checks.checked_extras(["sim", "serial"]) == {None, "sim", "serial"}


def test_the_machine_has_what_the_project_requires() -> None:
    found = machine.package_checks(None)
    names = {c.name for c in found}
    assert {"python", "eclipse-zenoh", "numpy", "pydantic", "msgpack", "typer"} <= names
    assert {"dynamixel-sdk", "cyclonedds"} <= names  # optional, reported either way
    assert not names & {"pytest", "matplotlib", "ruff"}  # dev tools and figures are not
    assert all(c.status in ("OK", "SKIP") for c in found), checks.format_report(found)


def test_report_format_and_exit_code() -> None:
    found = [
        Check("python", "OK", "3.11.7"),
        Check("swarm file", "FAIL", "invalid swarm file:\nline two", "fix it"),
        Check("clock offset", "SKIP", "not measured"),
    ]
    text = checks.format_report(found)
    lines = text.splitlines()
    assert lines[0] == "OK    python        3.11.7"
    assert lines[1] == "FAIL  swarm file    invalid swarm file:"
    assert lines[2].strip() == "line two" and lines[3].strip() == "fix: fix it"
    assert lines[-1] == "1 check(s) failed"
    assert checks.exit_code(found) == 1
    assert checks.exit_code(found[:1]) == 0
