"""Does `swarm view` keep up with 32 robots? Snapshots and frames per second in a real browser.

Run: `python bench/bench_view.py [--robots 32] [--seconds 10]`; writes bench/results/view.md.
The issue asks for 32 robots at 10 frames per second or more. The traffic of a 32-robot swarm
(every pose at 120 Hz, states, status, the leader) comes from a recording: an in-process run
(`swarm sim --engine inproc`, which 32 agent processes on two cores could not produce in real
time) replayed at its recorded pace (`swarm replay`) onto a router on 127.0.0.1, with
`swarm view` on the same bus and Debian's headless Chromium (through Playwright) showing the
page. The page counts the snapshots the server pushed and the frames it drew
(`window.swarmView.snapshots` / `frames`); both are read over a window of the replay.
"""

from __future__ import annotations

import argparse
import os
import platform
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

RESULT = Path(__file__).resolve().parent / "results" / "view.md"
CHROMIUM = "/usr/bin/chromium"
GOAL_FPS = 10.0


def swarm(*args: str) -> list[str]:
    return [sys.executable, "-m", "swarm", *args]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_for(check: Any, timeout_s: float, what: str) -> None:
    end = time.monotonic() + timeout_s
    while not check():
        if time.monotonic() > end:
            raise SystemExit(f"bench_view: timed out waiting for {what}")
        time.sleep(0.1)


def port_open(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", type=int, default=32)
    ap.add_argument("--seconds", type=float, default=10.0, help="measuring window")
    args = ap.parse_args()
    from playwright.sync_api import sync_playwright

    with tempfile.TemporaryDirectory(prefix="bench-view-") as tmp:
        run = Path(tmp) / "run"
        duration = args.seconds + 15.0
        subprocess.run(
            swarm(
                "sim", "--engine", "inproc", "--robots", str(args.robots), "--formation",
                "circle", "--duration", f"{duration:g}", "--out", str(run), "--no-live",
            ),
            check=True,
            stdout=subprocess.DEVNULL,
        )  # fmt: skip
        port = free_port()
        procs: list[subprocess.Popen[Any]] = []
        try:
            procs.append(
                subprocess.Popen(
                    swarm("router", "--listen", f"tcp/127.0.0.1:{port}"),
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                )
            )
            wait_for(lambda: port_open(port), 20, "the router")
            view = subprocess.Popen(
                swarm("view", "--config", str(run / "swarm.toml"), "--bus", f"local:{port}",
                      "--port", "0"),
                stdout=subprocess.PIPE,
                stderr=subprocess.DEVNULL,
                text=True,
            )  # fmt: skip
            procs.append(view)
            assert view.stdout is not None
            line = view.stdout.readline()
            url = line.split(" ", 1)[1].strip()
            procs.append(
                subprocess.Popen(
                    swarm("replay", str(run / "run.mcap"), "--bus", f"local:{port}"),
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                )
            )
            with sync_playwright() as pw:
                browser = pw.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
                page = browser.new_page(viewport={"width": 1400, "height": 900})
                page.goto(url)
                shown = (
                    "() => Object.values(window.swarmView.robots).filter(r => r.x !== null).length"
                )
                page.wait_for_function(f"({shown})() === {args.robots}", timeout=120_000)
                time.sleep(3.0)  # past the first burst of the replay
                counts = "() => [window.swarmView.snapshots, window.swarmView.frames]"
                s0, f0 = page.evaluate(counts)
                t0 = time.monotonic()
                time.sleep(args.seconds)
                s1, f1 = page.evaluate(counts)
                window = time.monotonic() - t0
                robots_shown = page.evaluate(shown)
                browser.close()
        finally:
            for p in reversed(procs):
                p.terminate()
                try:
                    p.wait(15)
                except subprocess.TimeoutExpired:
                    p.kill()
    snapshots, frames = (s1 - s0) / window, (f1 - f0) / window
    ok = snapshots >= GOAL_FPS and frames >= GOAL_FPS and robots_shown == args.robots
    load = os.getloadavg()
    text = "\n".join(
        [
            "# The live view with a large swarm (bench/bench_view.py)",
            "",
            f"`python bench/bench_view.py --robots {args.robots}`, {time.strftime('%Y-%m-%d')}, "
            f"Python {platform.python_version()}, Chromium headless, load average "
            f"{load[0]:.1f} / {load[1]:.1f} on {os.cpu_count()} cores.",
            "",
            f"A {args.robots}-robot circle recorded by the in-process engine, replayed at its "
            "recorded pace onto a router on 127.0.0.1 (every pose at 120 Hz, states, status, "
            f"the leader); `swarm view` on that bus, the page in headless Chromium, measured "
            f"over {window:.1f} s:",
            "",
            "| robots shown | snapshots pushed per s | frames drawn per s | goal |",
            "| --- | --- | --- | --- |",
            f"| {robots_shown} | {snapshots:.1f} | {frames:.1f} | >= {GOAL_FPS:g} per s: "
            f"{'met' if ok else 'NOT met'} |",
            "",
        ]
    )
    RESULT.write_text(text)
    print(text)
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
