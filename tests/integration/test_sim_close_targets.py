"""`swarm sim` refuses a plan whose targets come closer than two robots may stand."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.integration

CROWDED_LINE = """
name = "crowded"
mode = "continuous"

[template]
shape = "line"
spacing = 0.15

[[segment]]
type = "hold"
duration_s = 5.0
"""


def test_a_plan_with_targets_closer_than_two_robots_is_refused_before_anything_starts(
    tmp_path: Path,
) -> None:
    formation = tmp_path / "crowded.toml"
    formation.write_text(CROWDED_LINE)
    out = tmp_path / "run"
    argv = ["sim", "--robots", "3", "--formation", str(formation), "--out", str(out), "--no-live"]
    res = subprocess.run(
        [sys.executable, "-m", "swarm", *argv],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert res.returncode == 1
    assert "two targets come within 0.150 m" in res.stderr
    assert "--allow-close-targets" in res.stderr
    assert not (out / "metrics.json").exists()
    assert not (out / "logs" / "router.log").exists()  # refused before the router started
