"""Suite-wide settings: no Hypothesis deadlines, and with SWARM_REQUIRE_ALL=1 (set by
.ci/run) a skipped test fails.

Several tests skip when the host lacks something they need (systemd-analyze, openssl,
cyclonedds, PyYAML, a NatNet capture, network namespaces). On a laptop that is the right
answer; in CI it would let a suite vanish while the run stays green, so there every skip,
whether from `pytest.skip`, `skipif` or `importorskip` in a test or at module level, is
reported as a failure with its reason. Expected failures (`xfail`) keep their meaning.
"""

from __future__ import annotations

import os
from collections.abc import Generator
from typing import Any

import pytest
from hypothesis import settings

# Hypothesis's per-example deadline is a timing assertion: on a loaded two-core machine a
# first example that imports scipy or warms numpy can take a second. Verdicts must not depend
# on load, so examples have no deadline; speed is measured in bench/.
settings.register_profile("swarm", deadline=None, print_blob=True)
settings.load_profile("swarm")

REQUIRE_ALL = "SWARM_REQUIRE_ALL"


def _required() -> bool:
    return os.environ.get(REQUIRE_ALL) == "1"


def _reason(longrepr: Any) -> str:
    # A skip's longrepr is (file, line, "Skipped: why"); anything else, its text.
    if isinstance(longrepr, tuple) and len(longrepr) == 3:
        return str(longrepr[2]).removeprefix("Skipped: ")
    return str(longrepr)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(
    item: pytest.Item, call: pytest.CallInfo[None]
) -> Generator[None, Any, None]:
    outcome = yield
    report: pytest.TestReport = outcome.get_result()
    if _required() and report.skipped and not hasattr(report, "wasxfail"):
        report.outcome = "failed"
        report.longrepr = f"{REQUIRE_ALL}=1 but the test skipped: {_reason(report.longrepr)}"


@pytest.hookimpl(hookwrapper=True)
def pytest_make_collect_report(collector: pytest.Collector) -> Generator[None, Any, None]:
    outcome = yield
    report: pytest.CollectReport = outcome.get_result()
    if _required() and report.skipped:
        report.outcome = "failed"
        report.longrepr = f"{REQUIRE_ALL}=1 but the module skipped: {_reason(report.longrepr)}"
