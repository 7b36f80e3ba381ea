"""tests/conftest.py's CI switch: with SWARM_REQUIRE_ALL=1 every skip fails, xfail does not.

Each case runs pytest in a fresh interpreter on a small suite in a temporary folder, with
the suite's own conftest.py copied beside it, and reads the outcome from the exit status
and the summary line.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

CONFTEST = Path(__file__).resolve().parents[1] / "conftest.py"

TESTS = """
import pytest

def test_passes():
    pass

def test_skips():
    pytest.skip("no such tool on this host")

@pytest.mark.skipif(True, reason="not root")
def test_skipped_by_mark():
    pass

@pytest.mark.xfail(reason="a known failure", strict=True)
def test_known_failure():
    assert False
"""

MODULE_SKIP = """
import pytest

pytest.importorskip("no_such_module_here")

def test_never_collected():
    pass
"""


def run_suite(tmp_path: Path, source: str, require_all: bool) -> subprocess.CompletedProcess[str]:
    shutil.copy(CONFTEST, tmp_path / "conftest.py")
    (tmp_path / "test_case.py").write_text(source)
    (tmp_path / "test_other.py").write_text("def test_elsewhere():\n    pass\n")
    env = {k: v for k, v in os.environ.items() if k != "SWARM_REQUIRE_ALL"}
    if require_all:
        env["SWARM_REQUIRE_ALL"] = "1"
    return subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(tmp_path)],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_without_the_switch_a_skip_is_a_skip(tmp_path: Path) -> None:
    res = run_suite(tmp_path, TESTS, require_all=False)
    assert res.returncode == 0, res.stdout
    assert "2 passed, 2 skipped, 1 xfailed" in res.stdout


def test_with_the_switch_every_skip_fails_with_its_reason(tmp_path: Path) -> None:
    res = run_suite(tmp_path, TESTS, require_all=True)
    assert res.returncode == 1, res.stdout
    # A skip in the call is a failure; a skipif mark skips in setup, so there it is an error.
    assert "1 failed, 2 passed, 1 xfailed, 1 error" in res.stdout
    assert "SWARM_REQUIRE_ALL=1 but the test skipped: no such tool on this host" in res.stdout
    assert "SWARM_REQUIRE_ALL=1 but the test skipped: not root" in res.stdout


@pytest.mark.parametrize("require_all", [False, True])
def test_a_module_that_skips_fails_only_with_the_switch(tmp_path: Path, require_all: bool) -> None:
    res = run_suite(tmp_path, MODULE_SKIP, require_all=require_all)
    if not require_all:
        assert res.returncode == 0 and "1 passed, 1 skipped" in res.stdout, res.stdout
        return
    assert res.returncode != 0, res.stdout
    assert "SWARM_REQUIRE_ALL=1 but the module skipped" in res.stdout
    assert "no_such_module_here" in res.stdout
