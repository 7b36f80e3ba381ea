"""A sim's child process: its own session, and the control niceness where it may have it."""

from __future__ import annotations

import os
import sys
from pathlib import Path

from sim.processes import CONTROL_NICE, Child


def _autogroup_nice(pid: int) -> int | None:
    """The niceness of a process's scheduling autogroup, or None on a kernel without them."""
    try:
        text = Path(f"/proc/{pid}/autogroup").read_text()
    except OSError:
        return None
    return int(text.split("nice")[1])


def test_a_child_has_its_own_session_and_the_control_niceness(tmp_path: Path) -> None:
    # Popen returns once the child has exec'd, so its setup has run by then.
    child = Child(
        "sleeper",
        [sys.executable, "-c", "import time; time.sleep(60)"],
        tmp_path,
        nice=CONTROL_NICE,
    )
    try:
        pid = child.proc.pid
        assert os.getsid(pid) == pid and os.getpgid(pid) == pid
        ours = os.getpriority(os.PRIO_PROCESS, 0)
        if os.geteuid() == 0:
            assert os.getpriority(os.PRIO_PROCESS, pid) == max(ours + CONTROL_NICE, -20)
            group = _autogroup_nice(pid)
            assert group is None or group == CONTROL_NICE
        else:  # only root may raise priority: the child runs on as it is
            assert os.getpriority(os.PRIO_PROCESS, pid) == ours
    finally:
        child.terminate()
        child.proc.wait(10)
