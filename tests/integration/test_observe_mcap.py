"""run.mcap from `swarm sim`: complete, self-describing, plotted like the sim, replayed exactly.

CI size: 4 robots for 20 s in processes; the acceptance size (8 robots, 60 s, 120 Hz mocap)
in the in-process engine, where the recorder cannot be starved and so must miss nothing. In
processes at that size: bench/bench_recording.py, with its results in
bench/results/recording.md.

Whether every published sample reaches the recorder is not asserted here: the swarm's own
traffic is published drop-on-congestion (a stale pose must not queue), so on a starved
machine the router drops samples for a subscriber that falls behind, and the verdict would
measure the machine's load. The count is measured in the bench and printed here. The replay
is lossless (`BusProfile.lossless`), so its copy must be exact.
"""

from __future__ import annotations

import signal
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import msgpack
import numpy as np
import pytest
from conftest import free_port, port_open, wait_until
from mcap.reader import make_reader
from simrun import run_sim

from observe.channels import RAW, ROLE_KEY
from observe.plots import read_trace_csv
from observe.recording import iter_raw

pytestmark = [pytest.mark.integration, pytest.mark.slow]
TIME_TOLERANCE_S = 0.0012


def numbered_gaps(path: Path) -> dict[str, tuple[int, int]]:
    """Per key with frame/seq numbers: (received, published from first to last) if short."""
    numbers: dict[str, list[int]] = defaultdict(list)
    for event in iter_raw(path):
        if event.payload is None:
            continue
        body = msgpack.unpackb(event.payload)
        n = body.get("frame", body.get("seq"))
        if isinstance(n, int) and (body["type"] != "pose" or n > 0):
            numbers[event.key].append(n)
    gaps = {}
    for key, ns in numbers.items():
        published = ns[-1] - ns[0] + 1
        if len(ns) != published or len(set(ns)) != len(ns):
            gaps[key] = (len(ns), published)
    return gaps


def raw_sequences(path: Path) -> dict[str, list[bytes]]:
    seqs: dict[str, list[bytes]] = defaultdict(list)
    for event in iter_raw(path):
        if event.payload is not None:
            seqs[event.key].append(event.payload)
    return seqs


def matched_errors(sim_trace: Path, plot_trace: Path) -> tuple[int, float]:
    """Rows of the two traces at the same truth stamp, and the largest error difference.

    The two count time from slightly different origins (the sim's poll after all were alive,
    the recording's liveliness), so the offset is found as the one that pairs most rows.
    trace.csv keeps 5 significant digits, so t is known to 1 ms between 10 and 100 s; truth
    samples are 10 ms apart, so a 1.2 ms window still pairs each row with one sample.
    """
    a, b = read_trace_csv(sim_trace), read_trace_csv(plot_trace)
    assert a.robots == b.robots

    def nearest(shift: float) -> tuple[np.ndarray, np.ndarray]:
        target = a.t + shift
        k = np.clip(np.searchsorted(b.t, target), 1, len(b.t) - 1)
        k = np.where(np.abs(b.t[k - 1] - target) < np.abs(b.t[k] - target), k - 1, k)
        return k, np.abs(b.t[k] - target) < TIME_TOLERANCE_S

    best: tuple[int, float] = (0, 0.0)
    # Candidate offsets pair a few rows of the sim's trace with nearby recorded samples;
    # several, as any one of them may be a sample the recording lacks.
    for pivot in a.t[:: max(len(a.t) // 7, 1)]:
        for j in np.flatnonzero(np.abs(b.t - pivot) <= 2.0):
            shift = float(b.t[j] - pivot)
            hits = int(nearest(shift)[1].sum())
            if hits > best[0]:
                best = (hits, shift)
    hits, shift = best
    k, same = nearest(shift)
    diff = np.abs(a.errors[same] - b.errors[k[same]])
    return hits, float(diff.max()) if hits else float("nan")


def test_sim_recording_is_complete_plots_alike_and_replays(tmp_path: Path) -> None:
    out = tmp_path / "run"
    run_sim(out, "--robots", "4", "--duration", "20")
    recording = out / "run.mcap"

    with recording.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    assert summary.channels, "no channels"
    for channel in summary.channels.values():
        assert channel.schema_id in summary.schemas, channel.topic
        assert summary.schemas[channel.schema_id].data, channel.topic
    raw_topics = {c.topic for c in summary.channels.values() if c.metadata[ROLE_KEY] == RAW}
    assert {"swarm/default/poses/world", "swarm/default/sim/truth"} <= raw_topics
    decoded = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
    assert decoded["/tf"] == "foxglove.FrameTransforms"
    assert decoded["/scene"] == "foxglove.SceneUpdate"
    assert decoded["/robots/tb3_1/pose"] == "foxglove.PoseInFrame"
    gaps = numbered_gaps(recording)

    res = subprocess.run(
        [sys.executable, "-m", "swarm", "plot", str(recording), "--out", str(tmp_path / "p")],
        capture_output=True,
        text=True,
        timeout=180,
        check=False,
    )
    assert res.returncode == 0, res.stderr
    for name in ("paths.png", "errors.png", "timeline.png"):
        assert (tmp_path / "p" / name).stat().st_size > 10_000
    rows, worst = matched_errors(out / "trace.csv", tmp_path / "p" / "plot-trace.csv")
    sim_rows = len(read_trace_csv(out / "trace.csv").t)
    assert rows >= 100 and worst < 0.001, (rows, worst)

    original = raw_sequences(recording)
    port = free_port()
    router = subprocess.Popen(
        [sys.executable, "-m", "swarm", "router", "--listen", f"tcp/127.0.0.1:{port}"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        wait_until(lambda: port_open(port), 20, "the router")
        for speed in ("1", "5"):
            again = tmp_path / f"replayed-x{speed}.mcap"
            recorder = subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "swarm",
                    "record",
                    "--config",
                    str(out / "swarm.toml"),
                    "--bus",
                    f"local:{port}",
                    "--out",
                    str(again),
                ],
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
            )
            assert recorder.stdout is not None
            assert recorder.stdout.readline().startswith("recording"), recorder.stderr
            res = subprocess.run(
                [
                    sys.executable,
                    "-m",
                    "swarm",
                    "replay",
                    str(recording),
                    "--bus",
                    f"local:{port}",
                    "--speed",
                    speed,
                ],
                capture_output=True,
                text=True,
                timeout=240,
                check=False,
            )
            assert res.returncode == 0, res.stderr
            assert "replayed" in res.stdout and "[" not in res.stderr  # no progress bar off a TTY
            recorder.send_signal(signal.SIGINT)
            assert recorder.wait(60) == 0, recorder.stderr.read() if recorder.stderr else ""
            replayed = raw_sequences(again)
            assert set(replayed) == set(original), f"x{speed}"
            for key, payloads in original.items():
                assert len(replayed[key]) == len(payloads), f"x{speed} {key}"
                assert replayed[key] == payloads, f"x{speed} {key}: order differs"
    finally:
        router.terminate()
        router.wait(10)
    lost = {k: published - got for k, (got, published) in gaps.items()}
    print(f"recorded {rows} of the sim's {sim_rows} truth rows; samples lost per key: {lost}")


def test_an_in_process_recording_of_eight_robots_is_complete_and_plots_alike(
    tmp_path: Path,
) -> None:
    # The acceptance size: 8 robots, 60 s, 120 Hz mocap. In the in-process engine the
    # recorder is on the same bus as everything else and cannot be starved of CPU, so every
    # numbered message published must be in the file, and `swarm plot` must give the sim's
    # own errors.
    out = tmp_path / "run"
    m = run_sim(out, "--engine", "inproc", "--robots", "8", "--duration", "60")
    recording = out / "run.mcap"
    with recording.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    for channel in summary.channels.values():
        assert summary.schemas[channel.schema_id].data, channel.topic
    raw_topics = {c.topic for c in summary.channels.values() if c.metadata[ROLE_KEY] == RAW}
    assert "swarm/default/poses/world" in raw_topics
    # The world puts frames only: each robot's pose channel is decoded from them.
    decoded = {c.topic for c in summary.channels.values() if c.metadata[ROLE_KEY] != RAW}
    assert {f"/robots/tb3_{i}/pose" for i in range(1, 9)} <= decoded
    assert numbered_gaps(recording) == {}
    poses = sum(
        1 for e in iter_raw(recording) if e.payload is not None and e.key.endswith("/poses/world")
    )
    assert poses >= 0.99 * 120 * m["sim_time_s"]  # every mocap frame of the run
    res = subprocess.run(
        [sys.executable, "-m", "swarm", "plot", str(recording), "--out", str(tmp_path / "p")],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert res.returncode == 0, res.stderr
    rows, worst = matched_errors(out / "trace.csv", tmp_path / "p" / "plot-trace.csv")
    assert rows >= 1000 and worst < 0.001, (rows, worst)
