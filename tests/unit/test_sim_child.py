"""A sim's child process: its own process group, and the control niceness where it may."""

from __future__ import annotations

import os
import sys
from pathlib import Path

from sim.processes import CONTROL_NICE, Child


def test_a_child_has_its_own_group_and_the_control_niceness(tmp_path: Path) -> None:
    # Popen returns once the child has exec'd, so its setup has run by then.
    argv = [sys.executable, "-c", "import time; time.sleep(60)"]
    child = Child("sleeper", argv, tmp_path, nice=CONTROL_NICE)
    try:
        pid = child.proc.pid
        assert os.getpgid(pid) == pid  # a terminal's Ctrl-C reaches only the orchestrator
        ours = os.getpriority(os.PRIO_PROCESS, 0)
        if os.geteuid() == 0:
            assert os.getpriority(os.PRIO_PROCESS, pid) == max(ours + CONTROL_NICE, -20)
        else:  # only root may raise priority: the child runs on as it is
            assert os.getpriority(os.PRIO_PROCESS, pid) == ours
    finally:
        child.terminate()
        child.proc.wait(10)
