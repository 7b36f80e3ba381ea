"""`swarm view` in headless Chromium: robots where the world has them, badges, bus loss."""

from __future__ import annotations

import bisect
import contextlib
import json
import math
import os
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from conftest import free_port, port_open, wait_until
from observe_helpers import (
    BusListener,
    find_processes,
    first_line,
    process_running,
    sim_bus_port,
)
from simrun import WORLD_STALL_LIMIT_S

from sim.processes import CONTROL_NICE
from sim.report import coverage_problem
from swarm.protocol import Truth, decode

pytestmark = [pytest.mark.integration, pytest.mark.slow]
CHROMIUM = "/usr/bin/chromium"
playwright_api = pytest.importorskip("playwright.sync_api")
if not Path(CHROMIUM).exists():
    pytest.skip(
        "Debian's chromium is not installed (apt-get install chromium)", allow_module_level=True
    )

KILL_AT_S = 20.0
RUN_S = 40
ROBOTS_JS = "() => Object.values(window.swarmView.robots).filter(r => r.x !== null).length"


def swarm(*args: str) -> list[str]:
    return [sys.executable, "-m", "swarm", *args]


def start_view(config: Path, port: int) -> tuple[subprocess.Popen[str], str]:
    proc = subprocess.Popen(
        swarm("view", "--config", str(config), "--bus", f"local:{port}", "--port", "0"),
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    url = first_line(proc, "view ").split(" ", 1)[1]
    return proc, url


def start_router(port: int) -> subprocess.Popen[bytes]:
    proc = subprocess.Popen(
        swarm("router", "--listen", f"tcp/127.0.0.1:{port}"),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    wait_until(lambda: port_open(port), 20, "the router to listen")
    return proc


def stop(proc: subprocess.Popen[Any]) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def to_sim_niceness(ours: int) -> None:
    """Puts this thread, and whatever it starts from now on (the view, the browser, the replayed
    bus), at the niceness `swarm sim` gives its own processes.

    Only root may raise priority. Without it the sim's processes stay where they started, and
    a user's view and browser share the machine with them as equals; this puts the view and the
    browser on the sim's level as root too. Left at 0 against nine processes at nice -10 on two
    cores, they get too little of the machine to draw the page or keep up (docs/testing.md).
    """
    with contextlib.suppress(PermissionError):
        os.setpriority(os.PRIO_PROCESS, 0, ours + CONTROL_NICE)


def page_robots(page: Any) -> dict[str, dict[str, Any]]:
    robots: dict[str, dict[str, Any]] = page.evaluate("() => window.swarmView.robots")
    return robots


def page_wait(
    page: Any, js: str, timeout_s: float, what: str, state: Callable[[], str], arg: Any = None
) -> None:
    """`wait_for_function`, failing with what the page and the run were doing by then."""
    try:
        page.wait_for_function(js, arg=arg, timeout=timeout_s * 1000)
    except playwright_api.TimeoutError as e:
        raise AssertionError(f"waited {timeout_s:g} s for {what}: {state()}") from e


def test_view_shows_the_sim_follows_deaths_and_survives_the_bus(tmp_path: Path) -> None:
    run = tmp_path / "run"
    started = time.monotonic()
    sim = subprocess.Popen(
        swarm(
            "sim",
            "--robots",
            "4",
            "--formation",
            "f4-rotating-circle",
            "--duration",
            str(RUN_S),
            "--out",
            str(run),
            "--no-live",
            "--kill",
            f"tb3_2@{KILL_AT_S}",
        ),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    niceness = os.getpriority(os.PRIO_PROCESS, 0)
    procs: list[subprocess.Popen[Any]] = []
    truth: list[tuple[float, dict[str, tuple[float, float, float]]]] = []
    lock = threading.Lock()

    def on_truth(key: str, payload: bytes) -> None:
        m = decode(payload, Truth)
        with lock:
            truth.append((m.stamp, {k: tuple(v) for k, v in m.poses.items()}))  # type: ignore[misc]

    listener = None
    try:
        wait_until(lambda: sim_bus_port(run) is not None or sim.poll() is not None, 60, "the sim")
        port = sim_bus_port(run)
        assert port is not None, sim.stderr.read() if sim.stderr else ""
        listener = BusListener(port, "swarm/default/sim/truth", on_truth)
        # After the sim (its processes lower their niceness from their parent's) and the
        # listener (its Zenoh threads may be the first of this process, and outlive the test).
        to_sim_niceness(niceness)
        with playwright_api.sync_playwright() as pw:
            # The browser starts while the sim does: the robots move only for the run's
            # length, and the page must see them move.
            browser = pw.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
            page = browser.new_page(viewport={"width": 1400, "height": 900})
            agent_of = lambda: find_processes(str(run / "swarm.toml"), "agent", "tb3_2")  # noqa: E731
            wait_until(lambda: bool(agent_of()), 60, "tb3_2's agent to start")
            [agent] = agent_of()
            view, url = start_view(run / "swarm.toml", port)
            procs.append(view)
            page.goto(url)

            first: dict[str, dict[str, Any]] = {}  # the page's poses once it shows all four

            def state() -> str:
                since_stamp = min((r["pose_stamp"] for r in first.values()), default=math.inf)
                with lock:
                    newest_truth = truth[-1][0] if truth else None
                    since = [poses for stamp, poses in truth if stamp >= since_stamp]
                start = since[0] if since else {}
                moved = max(
                    (math.dist(p[n][:2], start[n][:2]) for p in since for n in p if n in start),
                    default=0.0,
                )
                page_state = page.evaluate(
                    """() => ({connected: window.swarmView.connected,
                        snapshots: window.swarmView.snapshots, busAge: window.swarmView.busAge,
                        robots: window.swarmView.robots})"""
                )
                return (
                    f"{time.monotonic() - started:.1f} s after the sim started, sim exit code "
                    f"{sim.poll()}, newest truth {newest_truth}, now {time.time():.3f}, "
                    f"the world moved a robot {moved:.3f} m since the page's first poses, "
                    f"page {page_state}"
                )

            page_wait(page, f"({ROBOTS_JS})() === 4", 60, "four robots on the page", state)

            # Positions: each robot where the world's truth had it at that pose's stamp.
            first = page_robots(page)
            page_wait(
                page,
                """(first) => Object.values(window.swarmView.robots).some(r =>
                    Math.hypot(r.x - first[r.name].x, r.y - first[r.name].y) > 0.05)""",
                60,
                "a robot to move 5 cm on the page",
                state,
                arg=first,
            )
            later = page_robots(page)
            newest = max(r["pose_stamp"] for r in later.values())
            wait_until(
                lambda: bool(truth) and truth[-1][0] >= newest, 10, "the truth listener to catch up"
            )
            with lock:
                stamps = [s for s, _ in truth]
                samples = list(truth)
            for name, r in later.items():
                k = bisect.bisect_left(stamps, r["pose_stamp"])
                assert 0 < k < len(samples), (name, r["pose_stamp"], stamps[0])
                (t0, lo), (t1, hi) = samples[k - 1], samples[k]
                # The world's truth on either side of the pose's stamp, interpolated: a busy
                # world's samples come late now and then, and at the robots' 0.21 m/s at most a
                # straight line across a gap the sim tests accept stays well inside 2 cm.
                assert t1 - t0 <= WORLD_STALL_LIMIT_S, (name, t0, t1)
                a = (r["pose_stamp"] - t0) / (t1 - t0)
                x = lo[name][0] + a * (hi[name][0] - lo[name][0])
                y = lo[name][1] + a * (hi[name][1] - lo[name][1])
                assert math.hypot(r["x"] - x, r["y"] - y) < 0.02, (name, r, x, y)

            # The sim SIGKILLs tb3_2's agent: its badge turns within a second of its death.
            wait_until(lambda: not process_running(agent), 60, "the sim to kill tb3_2's agent")
            page_wait(
                page,
                "() => document.querySelector('[data-robot=\"tb3_2\"]').dataset.alive === 'false'",
                1,
                "tb3_2's badge to turn dead",
                state,
            )
            alive = page.evaluate(
                "() => [...document.querySelectorAll('.badge')].map(b => b.dataset.alive)"
            )
            assert alive.count("true") == 3, alive
            fps_frames = page.evaluate("() => window.swarmView.frames")
            page.wait_for_timeout(2000)
            drawn = page.evaluate("() => window.swarmView.frames") - fps_frames
            assert drawn >= 20, f"{drawn} frames drawn in 2 s"
            shot = os.environ.get("OBSERVE_SCREENSHOT")
            page.screenshot(path=shot or str(tmp_path / "view.png"))

            # Run ends; the recording is replayed on a bus that then goes away and comes back.
            # The sim exits 1 when its trace missed too much of the run to judge the control,
            # which is no concern of the view's; anything else is.
            code = sim.wait(180)
            if code != 0:
                written = run / "metrics.json"
                short = written.exists() and coverage_problem(json.loads(written.read_text()))
                assert code == 1 and short, sim.stderr.read() if sim.stderr else ""
            assert (run / "run.mcap").stat().st_size > 10_000
            listener.close()
            listener = None
            stop(view)
            bus_port = free_port()
            router = start_router(bus_port)
            procs.append(router)
            view2, url2 = start_view(run / "swarm.toml", bus_port)
            procs.append(view2)
            page2 = browser.new_page()
            page2.goto(url2)
            replay = subprocess.Popen(
                swarm("replay", str(run / "run.mcap"), "--bus", f"local:{bus_port}"),
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
            procs.append(replay)
            page2.wait_for_function(f"({ROBOTS_JS})() >= 3", timeout=60_000)
            stop(router)
            stop(replay)
            page2.wait_for_function("() => window.swarmView.busAge > 1.0", timeout=20_000)
            assert page2.evaluate("() => window.swarmView.connected")
            before = page2.evaluate("() => window.swarmView.snapshots")
            router = start_router(bus_port)
            procs.append(router)
            replay = subprocess.Popen(
                swarm("replay", str(run / "run.mcap"), "--bus", f"local:{bus_port}"),
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
            procs.append(replay)
            page2.wait_for_function("() => window.swarmView.busAge < 0.5", timeout=30_000)
            assert page2.evaluate("() => window.swarmView.snapshots") > before
            browser.close()
    finally:
        if listener is not None:
            listener.close()
        for p in reversed(procs):
            stop(p)
        stop(sim)
        os.setpriority(os.PRIO_PROCESS, 0, niceness)
    assert shutil.which("chromium") or Path(CHROMIUM).exists()
