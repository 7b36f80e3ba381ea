"""deploy/systemd units and the OpenCR udev rule.

Each unit is parsed and its safety-relevant keys asserted; where `systemd-analyze` exists,
an instance of each unit (the swarm path pointed at this venv's, so that the executable
check can pass) must verify without a single warning.
"""

from __future__ import annotations

import configparser
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

DEPLOY = Path(__file__).resolve().parents[2] / "deploy"
SYSTEMD = DEPLOY / "systemd"
UNITS = ["swarm-agent@.service", "swarm-mocap.service", "swarm-router.service"]
INSTALLED_SWARM = "/opt/swarm/venv/bin/swarm"


def parse(name: str) -> configparser.ConfigParser:
    # systemd allows repeated keys; none of ours repeats, so strict parsing also catches typos.
    parser = configparser.ConfigParser(strict=True, interpolation=None)
    parser.optionxform = str  # type: ignore[assignment,method-assign]
    parser.read_string((SYSTEMD / name).read_text(), source=name)
    return parser


@pytest.mark.parametrize("name", UNITS)
def test_every_unit_has_the_sections_and_keys_it_needs(name: str) -> None:
    unit = parse(name)
    assert set(unit.sections()) == {"Unit", "Service", "Install"}
    service = unit["Service"]
    for key in ("User", "EnvironmentFile", "ExecStart", "Restart", "KillSignal"):
        assert key in service, f"{name}: [Service] {key}"
    assert service["User"] != "root"
    assert service["KillSignal"] == "SIGTERM"
    assert int(service["TimeoutStopSec"]) <= 10
    assert service["EnvironmentFile"] == "/etc/swarm/swarm.env"
    assert service["ExecStart"].startswith(INSTALLED_SWARM + " ")
    assert unit["Install"]["WantedBy"] == "multi-user.target"
    assert "network-online.target" in unit["Unit"]["After"]


def test_the_agent_unit_stops_the_robot_restarts_and_runs_ahead() -> None:
    service = parse("swarm-agent@.service")["Service"]
    assert "--robot %i" in service["ExecStart"]
    assert service["Restart"] == "on-failure"
    # SIGTERM reaches the agent (it sends zero) before anything is killed.
    assert service["KillMode"] == "mixed"
    assert int(service["Nice"]) == -10
    assert "dialout" in service["SupplementaryGroups"]
    assert service["ExecStartPre"].endswith("--check")
    assert service["ExecStartPre"].removesuffix(" --check") == service["ExecStart"]


def test_the_env_file_defines_every_variable_the_units_use() -> None:
    defined = {
        line.split("=", 1)[0]
        for line in (SYSTEMD / "swarm.env").read_text().splitlines()
        if "=" in line and not line.startswith("#")
    }
    for name in UNITS:
        text = (SYSTEMD / name).read_text()
        used = set(re.findall(r"\$\{?(\w+)\}?", text))
        assert used <= defined, f"{name}: {used - defined} not in swarm.env"


def verify(tmp_path: Path, name: str, text: str) -> subprocess.CompletedProcess[str]:
    unit = tmp_path / name
    unit.write_text(text)
    return subprocess.run(
        ["systemd-analyze", "verify", "--man=no", str(unit)],
        capture_output=True,
        text=True,
        check=False,
        timeout=60,
    )


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="no systemd-analyze")
@pytest.mark.parametrize("name", UNITS)
def test_systemd_analyze_verify_is_clean(tmp_path: Path, name: str) -> None:
    swarm = Path(sys.executable).with_name("swarm")
    assert swarm.exists()
    text = (SYSTEMD / name).read_text().replace(INSTALLED_SWARM, str(swarm))
    instance = name.replace("@.", "@tb3_1.")  # a template verifies as one of its instances
    res = verify(tmp_path, instance, text)
    assert res.returncode == 0 and res.stderr.strip() == "", res.stderr


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="no systemd-analyze")
def test_systemd_analyze_catches_a_broken_unit(tmp_path: Path) -> None:
    """The verify test above can fail: a misspelt key and a missing binary are reported."""
    text = (SYSTEMD / "swarm-router.service").read_text().replace("Nice", "Nicee")
    text = text.replace("KillSignal=", "KillSignall=")
    res = verify(tmp_path, "swarm-router.service", text)
    assert "KillSignall" in res.stderr
    assert "not executable" in res.stderr or res.returncode != 0


def test_udev_rule_matches_the_opencr_and_grants_dialout() -> None:
    lines = [
        line
        for line in (DEPLOY / "udev" / "99-opencr.rules").read_text().splitlines()
        if line.strip() and not line.startswith("#")
    ]
    assert len(lines) == 1
    pairs = dict(re.findall(r'([A-Z_]+(?:\{\w+\})?)\+?=+"([^"]*)"', lines[0]))
    assert pairs["SUBSYSTEM"] == "tty"
    assert pairs["ATTRS{idVendor}"] == "0483" and pairs["ATTRS{idProduct}"] == "5740"
    assert pairs["GROUP"] == "dialout" and pairs["MODE"] == "0660"
    assert pairs["SYMLINK"] == "opencr"
    assert pairs["ENV{ID_MM_DEVICE_IGNORE}"] == "1"
