"""A sim's child process: its own process group, and the control niceness where it may."""

from __future__ import annotations

import os
import sys
import threading
from pathlib import Path

from sim.processes import CONTROL_NICE, WORLD_NICE, Child, own_priority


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


def test_own_priority_moves_every_thread_of_the_process_and_puts_it_back() -> None:
    started = threading.Event()
    done = threading.Event()
    tid: list[int] = []

    def worker() -> None:  # a thread that already runs, as Zenoh's do
        tid.append(threading.get_native_id())
        started.set()
        done.wait(30)

    thread = threading.Thread(target=worker)
    thread.start()
    try:
        assert started.wait(30)
        ours = os.getpriority(os.PRIO_PROCESS, 0)
        with own_priority(WORLD_NICE):
            inside = {os.getpriority(os.PRIO_PROCESS, t) for t in (0, tid[0])}
        after = {os.getpriority(os.PRIO_PROCESS, t) for t in (0, tid[0])}
    finally:
        done.set()
        thread.join()
    if os.geteuid() == 0:
        assert inside == {max(ours + WORLD_NICE, -20)}
    else:  # only root may raise priority
        assert inside == {ours}
    assert after == {ours}
