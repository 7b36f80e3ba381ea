"""The run folder's figures: a small swarm's legends name every robot, a large one's none."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sim.metrics import Trace
from sim.rundir import LEGEND_MAX_ROBOTS, write_figures


def ring_trace(robots: int, samples: int = 20) -> Trace:
    angle = np.linspace(0.0, 2 * np.pi, robots, endpoint=False)
    poses = np.zeros((samples, robots, 3))
    poses[:, :, 0], poses[:, :, 1] = np.cos(angle), np.sin(angle)
    return Trace(
        robots=[f"tb3_{i + 1}" for i in range(robots)],
        t=np.arange(samples) / 10.0,
        poses=poses,
        targets=poses[:, :, :2].copy(),
        errors=np.zeros((samples, robots)),
        commands=np.zeros((samples, robots, 2)),
        applied=np.zeros((samples, robots, 2)),
    )


def legend_labels(tmp_path: Path, trace: Trace, monkeypatch: pytest.MonkeyPatch) -> list[list[str]]:
    """The labels of every legend write_figures draws, figure by figure."""
    from matplotlib.axes import Axes

    drawn: list[list[str]] = []
    original = Axes.legend

    def recording(self: Axes, *args: object, **kwargs: object) -> object:
        drawn.append(self.get_legend_handles_labels()[1])
        return original(self, *args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(Axes, "legend", recording)
    files = write_figures(tmp_path, trace, "ring")
    assert [f.name for f in files] == ["paths.png", "errors.png"]
    return drawn


def test_a_small_swarms_figures_name_every_robot(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    pytest.importorskip("matplotlib")
    trace = ring_trace(LEGEND_MAX_ROBOTS)
    paths, errors = legend_labels(tmp_path, trace, monkeypatch)
    assert paths == trace.robots
    assert errors[: len(trace.robots)] == trace.robots


def test_a_large_swarms_figures_name_no_robot(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    pytest.importorskip("matplotlib")
    trace = ring_trace(LEGEND_MAX_ROBOTS + 1)
    drawn = legend_labels(tmp_path, trace, monkeypatch)
    # paths.png draws no legend at all; errors.png keeps the settle band's
    assert len(drawn) == 1
    assert not set(drawn[0]) & set(trace.robots)
    assert any("settle band" in label for label in drawn[0])
