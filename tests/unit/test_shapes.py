"""Formation templates: circle, line (centred and ray), explicit offsets, for any N."""

from __future__ import annotations

import itertools
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from leader import shapes
from leader.catalog import resolve
from swarm.config import SafetySection
from swarm.geometry import wrap_angle


def names(n: int) -> list[str]:
    return [f"tb3_{i + 1}" for i in range(n)]


@given(st.integers(1, 12), st.floats(0.1, 3.0), st.floats(-math.pi, math.pi))
def test_circle_is_evenly_spaced_at_the_radius(n: int, radius: float, phase: float) -> None:
    off = shapes.circle(names(n), radius, phase)
    assert list(off) == names(n)
    pts = list(off.values())
    for x, y in pts:
        assert math.hypot(x, y) == pytest.approx(radius, abs=1e-9)
    x1, y1 = pts[0]
    assert wrap_angle(math.atan2(y1, x1) - phase) == pytest.approx(0.0, abs=1e-9)
    if n > 1:
        chord = 2 * radius * math.sin(math.pi / n)
        assert shapes.min_separation(off) == pytest.approx(chord, rel=1e-9)


def test_circle_agent_order_is_counter_clockwise_from_phase() -> None:
    off = shapes.circle(names(4), 0.5, math.pi / 2)
    assert off["tb3_1"] == pytest.approx((0.0, 0.5))
    assert off["tb3_2"] == pytest.approx((-0.5, 0.0))
    assert off["tb3_3"] == pytest.approx((0.0, -0.5))
    assert off["tb3_4"] == pytest.approx((0.5, 0.0))
    # Exactly zero, not 6e-17: templates print as the numbers they stand for.
    assert off["tb3_1"][0] == 0.0


@given(st.integers(1, 10), st.floats(0.05, 1.0), st.floats(-math.pi, math.pi))
def test_centred_line(n: int, spacing: float, angle: float) -> None:
    pts = list(shapes.line(names(n), spacing, angle).values())
    cx = sum(p[0] for p in pts) / n
    cy = sum(p[1] for p in pts) / n
    assert (cx, cy) == pytest.approx((0.0, 0.0), abs=1e-9)
    for a, b in itertools.pairwise(pts):
        assert math.dist(a, b) == pytest.approx(spacing, rel=1e-9)
        heading = math.atan2(b[1] - a[1], b[0] - a[0])
        assert wrap_angle(heading - angle) == pytest.approx(0.0, abs=1e-9)


def test_ray_puts_agent_k_at_first_plus_k_spacing() -> None:
    off = shapes.line(names(4), 0.3, 0.0, first=0.3)
    assert [off[n][0] for n in names(4)] == pytest.approx([0.3, 0.6, 0.9, 1.2])
    assert all(off[n][1] == 0.0 for n in names(4))


def test_explicit_offsets_and_errors() -> None:
    off = shapes.explicit(names(2), [(1.0, 2.0), (3.0, 4.0)])
    assert off == {"tb3_1": (1.0, 2.0), "tb3_2": (3.0, 4.0)}
    with pytest.raises(ValueError, match="2 offsets given for 3 robots"):
        shapes.explicit(names(3), [(1.0, 2.0), (3.0, 4.0)])
    with pytest.raises(ValueError, match="radius"):
        shapes.circle(names(3), 0.0)
    with pytest.raises(ValueError, match="spacing"):
        shapes.line(names(3), -1.0)
    with pytest.raises(ValueError, match="at least one robot"):
        shapes.circle([], 1.0)
    assert shapes.min_separation({"a": (0.0, 0.0)}) == math.inf


@pytest.mark.parametrize("n", [2, 3, 4, 8, 16, 32, 100])
def test_a_ring_sized_for_n_keeps_neighbours_the_safe_spacing_apart(n: int) -> None:
    names = [f"r{i}" for i in range(n)]
    radius = shapes.ring_radius(n, 0.5)
    assert radius >= 0.5
    ring = shapes.circle(names, radius)
    assert not shapes.too_close(shapes.min_separation(ring))
    # and no larger than it must be: the least radius that keeps the spacing, or 0.5
    if radius > 0.5:
        assert shapes.too_close(shapes.min_separation(shapes.circle(names, radius * 0.99)))


def test_standing_targets_keep_the_filters_barrier_whatever_the_headings() -> None:
    on = SafetySection()
    need = on.min_distance_m + 2 * on.look_ahead_m  # between the look-ahead points
    assert shapes.standing_spacing(on) == pytest.approx(need + 2 * on.look_ahead_m)
    assert shapes.standing_spacing(SafetySection(enabled=False)) == shapes.SAFE_SPACING_M
    # The built-in ring of 16 is sized by it: back to back, the points still keep `need`.
    plan = resolve("circle", [f"tb3_{i}" for i in range(1, 17)])
    assert plan.safe_spacing_m == shapes.standing_spacing(on)
    assert plan.min_separation_m >= plan.safe_spacing_m - 1e-9
    assert plan.min_separation_m - 2 * on.look_ahead_m >= need - 1e-9


def test_min_separation_is_the_closest_pair() -> None:
    offsets = {"a": (0.0, 0.0), "b": (3.0, 4.0), "c": (0.3, 0.4)}
    assert shapes.min_separation(offsets) == pytest.approx(0.5)
    assert shapes.min_separation({"a": (0.0, 0.0)}) == math.inf
