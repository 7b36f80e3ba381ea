"""`swarm record` observes a swarm started by someone else and writes its run folder."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import tomli_w

from swarm.config import default_config

pytestmark = pytest.mark.integration


def test_record_writes_the_run_folder(router_port: int, tmp_path: Path) -> None:
    cfg = tmp_path / "swarm.toml"
    cfg.write_text(tomli_w.dumps(default_config(2)))
    starts = tmp_path / "starts.json"
    starts.write_text(json.dumps({"tb3_1": [0.3, 0.4, 0.0], "tb3_2": [-0.5, -0.2, 2.0]}))
    common = ["--config", str(cfg), "--bus", f"local:{router_port}"]
    argvs = [
        ["world", *common, "--starts", str(starts)],
        ["leader", *common, "--formation", "circle"],
        ["agent", *common, "--robot", "tb3_1"],
        ["agent", *common, "--robot", "tb3_2"],
    ]
    procs = [
        subprocess.Popen(
            [sys.executable, "-m", "swarm", *a],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        for a in argvs
    ]
    out = tmp_path / "run"
    try:
        res = subprocess.run(
            [
                sys.executable,
                "-m",
                "swarm",
                "record",
                *common,
                "--duration",
                "12",
                "--out",
                str(out),
            ],
            capture_output=True,
            text=True,
            timeout=120,
            check=False,
        )
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            p.wait(10)
    assert res.returncode == 0, res.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["formation"] == "circle" and metrics["robots"] == 2
    assert metrics["duration_s"] == pytest.approx(12, abs=1)
    assert metrics["summary"]["final_error_max_m"] < 0.05
    assert (out / "trace.csv").exists() and (out / "paths.png").exists()
