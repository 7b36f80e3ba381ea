"""The formation catalogue: built-ins, the seven shipped files, user files, both modes."""

from __future__ import annotations

import copy
import math
from pathlib import Path

import numpy as np
import pytest

from leader import shapes
from leader.catalog import (
    TURNING_HOLD_S,
    TURNING_SPEED_CAP_MPS,
    FormationError,
    builtin_names,
    resolve,
    shipped_names,
    turning_ring,
)
from leader.cli import describe
from leader.feasibility import Limits, peaks
from leader.motions import sample_array
from leader.reference import Plan
from swarm.config import SafetySection, default_config, parse_config

SHIPPED = [
    "f1-circle",
    "f2-line",
    "f3-line-shift",
    "f4-rotating-circle",
    "f5-rotating-line",
    "f6-spiral",
    "f7-flower",
]
INFORMED = {
    "f1-circle": [1, 4],
    "f2-line": [2, 3],
    "f3-line-shift": [1, 2, 3, 4],
    "f4-rotating-circle": [1],
    "f5-rotating-line": [3],
    "f6-spiral": [1, 2],
    "f7-flower": [2],
}


def robots(n: int = 4) -> list[str]:
    return [r["name"] for r in default_config(n)["robots"]]


def xi_at(plan: Plan, t: float | list[float]) -> np.ndarray:
    return sample_array(plan.reference, np.atleast_1d(t)).value


def accepts_graph(plan: Plan, n: int) -> None:
    """The swarm file's own validation accepts the plan's graph for these robots."""
    data = copy.deepcopy(default_config(n))
    assert plan.graph is not None
    data["graph"] = plan.graph
    cfg = parse_config(data, plan.name)
    assert cfg.unreachable_indices() == []


def test_the_seven_formations_ship() -> None:
    assert shipped_names() == SHIPPED
    assert builtin_names() == ["circle", "rotating-circle"]


@pytest.mark.parametrize("name", SHIPPED)
@pytest.mark.parametrize("mode", ["continuous", "step"])
def test_every_shipped_file_loads_and_its_graph_connects(name: str, mode: str) -> None:
    plan = resolve(name, robots(), mode)
    assert plan.name == name and plan.mode == mode
    assert list(plan.offsets) == robots()
    assert plan.duration_s is not None and plan.duration_s > 0
    accepts_graph(plan, 4)
    assert plan.graph is not None
    assert plan.graph["random"]["p"] == 0.6  # type: ignore[index]
    assert plan.graph["informed"] == [f"tb3_{k}" for k in INFORMED[name]]
    assert plan.segments[-1].end_s == pytest.approx(plan.duration_s)
    assert "WARNING" not in " ".join(plan.notes)


@pytest.mark.parametrize("name", SHIPPED)
def test_continuous_plans_keep_every_robot_within_the_limits(name: str) -> None:
    plan = resolve(name, robots())
    assert plan.duration_s is not None
    pk = peaks(plan.reference, plan.offsets, plan.duration_s, step=0.004)
    limits = Limits()
    assert pk.wheel_mps <= limits.max_wheel_mps * 0.85
    assert pk.accel_mps2 <= limits.max_accel_mps2 * 0.85
    assert pk.angular_accel_radps2 <= limits.max_angular_accel_radps2 * 0.85
    assert pk.min_separation_m >= 0.25


@pytest.mark.parametrize("n", [2, 4, 5, 6, 8])
def test_shipped_files_plan_for_other_swarm_sizes(n: int) -> None:
    for name in SHIPPED:
        if name != "f3-line-shift" and max(INFORMED[name]) > n:  # f3: "all" informed
            with pytest.raises(FormationError, match="does not exist"):
                resolve(name, robots(n))
            continue
        plan = resolve(name, robots(n))
        assert len(plan.offsets) == n
        accepts_graph(plan, n)


def test_retiming_notes_say_what_changed() -> None:
    f7 = resolve("f7-flower", robots())
    assert f7.retimed_from_s == pytest.approx(52.0)  # hold 5 + ramped lap 42 + hold 5
    assert f7.duration_s is not None and f7.duration_s > 150
    text = "\n".join(f7.notes)
    assert "f7-flower: flower lap 42.0 s -> " in text
    assert "0.21 m/s per wheel" in text
    assert "soft absolute value" in text
    f4 = resolve("f4-rotating-circle", robots())
    assert f4.retimed_from_s is None
    assert any("no retiming" in n for n in f4.notes)
    assert resolve("f5-rotating-line", robots()).retimed_from_s == pytest.approx(44.0)


def test_f4_step_mode_is_the_reports_pi_over_5_every_3_s() -> None:
    plan = resolve("f4-rotating-circle", robots(), "step")
    hold = 5.0  # after the gathering gate
    t = hold + np.arange(0.0, 60.0, 0.5)
    jet = sample_array(plan.reference, t)
    k = np.floor((t - hold) / 3.0)
    np.testing.assert_allclose(jet.value[:, 2], k * math.pi / 5, atol=1e-12, rtol=0)
    np.testing.assert_array_equal(jet.d1, 0.0)
    np.testing.assert_array_equal(jet.d2, 0.0)
    np.testing.assert_array_equal(jet.value[:, :2], [[0.0, -0.5]] * len(t))
    assert xi_at(plan, hold + 60.0)[0, 2] == pytest.approx(4 * math.pi, abs=1e-12)
    assert plan.steady_after_s == pytest.approx(hold)


def test_f6_step_mode_grows_0_1_m_and_turns_pi_over_5_every_3_s() -> None:
    plan = resolve("f6-spiral", robots(), "step")
    t = 3.0 + 3.0 * np.arange(11) + 1.0
    xi = xi_at(plan, list(t))
    np.testing.assert_allclose(np.diff(xi[:, 2]), math.pi / 5, atol=1e-12, rtol=0)
    np.testing.assert_allclose(np.diff(xi[:, 3]), 0.1, atol=1e-12, rtol=0)
    assert xi[0, 3] == pytest.approx(0.5) and xi[-1, 3] == pytest.approx(1.5)


def test_f7_step_mode_uses_the_exact_eq_4_2() -> None:
    plan = resolve("f7-flower", robots(), "step")
    t = 5.0 + 2.0 * np.arange(21) + 0.5
    xi = xi_at(plan, list(t))
    np.testing.assert_allclose(np.diff(xi[:, 2]), math.pi / 10, atol=1e-12, rtol=0)
    np.testing.assert_allclose(xi[:, 3], np.abs(np.sin(4 * xi[:, 2])) + 0.5, atol=1e-12)


def test_formations_from_random_starts_that_move_wait_for_the_robots_to_gather() -> None:
    for name in ("f4-rotating-circle", "f7-flower"):
        gather = resolve(name, robots()).gather
        assert gather is not None and gather.tolerance_m == pytest.approx(0.12)
    for name in ("f1-circle", "f2-line"):  # static from random starts: the assignment only
        gather = resolve(name, robots()).gather
        assert gather is not None and gather.assign
        assert resolve(name, robots()).steady_after_s is None


def test_f3_is_a_move_of_xi_only() -> None:
    cont = resolve("f3-line-shift", robots())
    step = resolve("f3-line-shift", robots(), "step")
    assert cont.offsets == step.offsets == resolve("f2-line", robots()).offsets
    start, end = xi_at(cont, [0.0, cont.duration_s or 0.0])
    np.testing.assert_allclose(start, (0.0, -0.5, math.radians(30), 1.0), atol=1e-12)
    np.testing.assert_allclose(end, (0.0, -1.0, 0.0, 1.0), atol=1e-12)
    # Step mode: the report's switch, at once.
    np.testing.assert_allclose(xi_at(step, 0.0)[0], (0.0, -1.0, 0.0, 1.0), atol=1e-12)
    # The robots start on formation two's line, facing 30 degrees.
    assert cont.starts is not None
    for name, (x, y, yaw) in cont.starts.items():
        ox, _ = cont.offsets[name]
        c = math.cos(math.radians(30))
        s = math.sin(math.radians(30))
        assert (x, y) == pytest.approx((ox * c, -0.5 + ox * s))
        assert yaw == pytest.approx(math.radians(30))


def test_fixed_starts_follow_the_report() -> None:
    f6 = resolve("f6-spiral", robots())
    assert f6.starts is not None
    pts = [f6.starts[r][:2] for r in robots()]
    assert pts == [pytest.approx(p, abs=1e-12) for p in [(0, 0.5), (-0.5, 0), (0, -0.5), (0.5, 0)]]
    f5 = resolve("f5-rotating-line", robots())
    assert f5.starts is not None
    for k, r in enumerate(robots(), start=1):
        x, y, yaw = f5.starts[r]
        assert math.hypot(x, y) == pytest.approx(0.35 * k)
        assert math.atan2(y, x) == pytest.approx(math.radians(-36))  # 9 pi / 5, the end
        assert yaw == pytest.approx(math.radians(54), abs=1e-3)  # along its circle, CCW
    for name in ("f1-circle", "f2-line", "f4-rotating-circle", "f7-flower"):
        assert resolve(name, robots()).starts is None


def test_describe_keeps_the_contract_and_adds_keys() -> None:
    d = describe(resolve("f5-rotating-line", robots()))
    for key in ("formation", "offsets", "graph", "starts", "duration_s", "notes"):
        assert key in d
    assert d["mode"] == "continuous"
    assert d["retimed_from_s"] == pytest.approx(44.0)
    assert d["steady_after_s"] == pytest.approx(10.0, abs=0.2)
    kinds = [s["kind"] for s in d["segments"]]  # type: ignore[attr-defined]
    assert kinds == ["hold", "rotate", "hold"]


def test_builtins_are_unchanged() -> None:
    circle = resolve("circle", robots())
    assert circle.reference.sample(5.0).xi == (0.0, 0.0, 0.0, 1.0)
    assert all(math.hypot(*o) == pytest.approx(0.5) for o in circle.offsets.values())
    assert circle.graph is None and circle.duration_s is None
    rot = resolve("rotating-circle", robots())
    s = rot.reference.sample(3.0)
    assert s.xi[:2] == (0.0, -0.5)
    assert s.xi[2] == pytest.approx(math.pi / 5)
    assert s.xi_rate[2] == pytest.approx(math.pi / 15)
    assert rot.reference.duration_s is None
    step = resolve("rotating-circle", robots(), "step")
    assert step.reference.sample(7.0).xi[2] == pytest.approx(2 * math.pi / 5, abs=1e-12)
    assert step.reference.sample(7.0).xi_rate == (0.0, 0.0, 0.0, 0.0)


def test_prefix_and_errors() -> None:
    assert resolve("f4", robots()).name == "f4-rotating-circle"
    with pytest.raises(FormationError, match="unknown formation 'nope'"):
        resolve("nope", robots())
    with pytest.raises(FormationError, match="no such file"):
        resolve("/nonexistent/x.toml", robots())
    with pytest.raises(FormationError, match="mode"):
        resolve("f1-circle", robots(), "jumpy")


USER_FILE = """
name = "patrol"
[template]
shape = "offsets"
points = [[0.3, 0.0], [-0.3, 0.0], [0.0, 0.3]]
[start]
x = -1.0
[[segment]]
type = "path"
points = [[0.0, 0.5], [1.0, 0.0]]
speed_mps = 0.3
heading = "tangent"
[[segment]]
type = "hold"
duration_s = 2.0
[graph]
edges = [[1, 2], [2, 3]]
informed = [1]
[starts]
kind = "explicit"
points = [[-0.7, 0.0, 0.0], [-1.3, 0.0, 0.0], [-1.0, 0.3, 90.0]]
"""


def test_a_users_file(tmp_path: Path) -> None:
    f = tmp_path / "patrol.toml"
    f.write_text(USER_FILE)
    names = ["a", "b", "c"]
    plan = resolve(str(f), names)
    assert plan.name == "patrol"
    assert plan.offsets == {"a": (0.3, 0.0), "b": (-0.3, 0.0), "c": (0.0, 0.3)}
    assert plan.graph == {"edges": [["a", "b"], ["b", "c"]], "informed": ["a"]}
    assert plan.starts is not None and plan.starts["c"][2] == pytest.approx(math.pi / 2)
    end = xi_at(plan, plan.duration_s or 0.0)[0]
    assert end[:2] == pytest.approx((1.0, 0.0))
    assert plan.duration_s is not None
    pk = peaks(plan.reference, plan.offsets, plan.duration_s, step=0.004)
    assert pk.wheel_mps <= 0.21 * 0.85


@pytest.mark.parametrize(
    ("patch", "message"),
    [
        (("speed_mps = 0.3", "speed_mps = -1"), "segment.0.path.speed_mps"),
        (('shape = "offsets"', 'shape = "blob"'), "template"),
        (("informed = [1]", "informed = [9]"), "agent 9 does not exist"),
        (("edges = [[1, 2], [2, 3]]", "edges = [[1, 2]]"), "no path to an informed agent"),
        (('kind = "explicit"', 'kind = "random"'), "points"),
        (('[[segment]]\ntype = "hold"', '[[segment]]\ntype = "hold"\nbogus = 1'), "bogus"),
        (("name = ", "name = = "), "not valid TOML"),
    ],
)
def test_bad_files_name_the_problem(tmp_path: Path, patch: tuple[str, str], message: str) -> None:
    f = tmp_path / "bad.toml"
    f.write_text(USER_FILE.replace(*patch, 1))
    with pytest.raises(FormationError, match=message):
        resolve(str(f), ["a", "b", "c"])


def test_a_flower_must_start_on_its_curve(tmp_path: Path) -> None:
    f = tmp_path / "fl.toml"
    f.write_text("""
[template]
shape = "circle"
radius = 1.0
[[segment]]
type = "flower"
rate_deg_s = 9.0
turn_deg = 90.0
""")
    with pytest.raises(FormationError, match=r"starts at scale 0\.5"):
        resolve(str(f), robots())


def test_a_bad_seed_is_replaced_with_a_note(tmp_path: Path) -> None:
    f = tmp_path / "g.toml"
    f.write_text("""
[template]
shape = "circle"
[[segment]]
type = "hold"
duration_s = 5
[graph]
p = 0.3
seed = 0
informed = [1]
""")
    plan = resolve(str(f), robots(5))
    accepts_graph(plan, 5)
    seed = plan.graph["random"]["seed"]  # type: ignore[index]
    if seed != 0:
        assert any("using seed" in n for n in plan.notes)


@pytest.mark.parametrize("spec", ["circle", "rotating-circle"])
def test_the_built_in_ring_grows_with_the_swarm_and_assigns_slots(spec: str) -> None:
    small = resolve(spec, [f"tb3_{i}" for i in range(1, 5)])
    assert small.offsets["tb3_1"] == pytest.approx((0.5, 0.0))  # the report's radius
    big = resolve(spec, [f"tb3_{i}" for i in range(1, 33)])
    radius = math.hypot(*big.offsets["tb3_1"])
    assert radius > 1.2 and any("radius" in n for n in big.notes)
    assert not shapes.too_close(big.min_separation_m)
    assert big.gather is not None and big.gather.assign


def test_a_turning_ring_keeps_the_reports_ring_while_neighbours_can_follow_on_it() -> None:
    safety = SafetySection()
    report_rate = math.pi / 15  # pi/5 every 3 s
    radius, rate = turning_ring(4, safety)
    assert radius == 0.5 and rate == pytest.approx(report_rate)
    previous = 0.5
    for n in (8, 12, 16, 32):
        radius, rate = turning_ring(n, safety)
        speed = rate * radius
        apart = 2 * radius * math.sin(math.pi / n)
        need = shapes.moving_spacing(speed, safety) + shapes.SPACING_SLACK_M
        assert apart == pytest.approx(need, abs=1e-6)  # the least ring that fits
        assert speed <= TURNING_SPEED_CAP_MPS + 1e-12 and rate <= report_rate + 1e-12
        assert radius > previous
        previous = radius


def test_a_built_in_turning_ring_too_big_for_the_report_gathers_holds_then_turns() -> None:
    robots16 = [f"tb3_{i}" for i in range(1, 17)]
    plan = resolve("rotating-circle", robots16)
    radius, rate = turning_ring(16)
    assert math.hypot(*plan.offsets["tb3_1"]) == pytest.approx(radius)
    assert plan.gather is not None and plan.steady_after_s == TURNING_HOLD_S
    still = sample_array(plan.reference, np.array([0.0, TURNING_HOLD_S - 0.1]))
    np.testing.assert_array_equal(still.d1, 0.0)
    cruising = plan.reference.sample(TURNING_HOLD_S + 60.0)
    assert cruising.xi_rate[2] == pytest.approx(rate)
    assert cruising.xi[:2] == pytest.approx((0.0, -0.5))  # about the report's centre
    assert any("deg/s" in n for n in plan.notes)
    # Its own graph: two neighbours on either side of the ring (the default ring has one).
    assert plan.graph is not None and plan.graph["informed"] == ["tb3_1"]
    edges = plan.graph["edges"]
    assert isinstance(edges, list) and len(edges) == 32
    assert {"tb3_16", "tb3_2"} <= {b for a, b in edges if a == "tb3_1"} | {
        a for a, b in edges if b == "tb3_1"
    }
    assert resolve("rotating-circle", robots()).graph is None  # the report's, on the swarm's
    # Step mode: the robots chase each step at top speed, so the ring is sized for that.
    step = resolve("rotating-circle", robots16, "step")
    step_radius, step_rate = turning_ring(16, step=True)
    assert step_radius > radius
    assert math.hypot(*step.offsets["tb3_1"]) == pytest.approx(step_radius)
    late = step.reference.sample(TURNING_HOLD_S + 7.0)
    assert late.xi[2] == pytest.approx(2 * 3.0 * step_rate) and late.xi_rate == (0.0,) * 4


@pytest.mark.parametrize(("n", "k"), [(2, 1), (3, 1), (4, 1), (5, 2)])
def test_a_small_ring_widened_by_a_gentle_filter_gets_the_lattice_it_has_room_for(
    n: int, k: int
) -> None:
    # A filter this gentle (gamma 0.05) needs metres between followers: even 2 robots widen.
    names = [f"tb3_{i}" for i in range(1, n + 1)]
    plan = resolve("rotating-circle", names, safety=SafetySection(gamma=0.05))
    assert math.hypot(*plan.offsets["tb3_1"]) > 0.5 and plan.graph is not None
    assert f"k = {k}" in plan.notes[-1]
    edges = plan.graph["edges"]
    assert isinstance(edges, list)
    linked = {names[0]}
    for _ in names:  # everyone reachable from the informed robot
        linked |= {b for a, b in edges if a in linked} | {a for a, b in edges if b in linked}
    assert linked == set(names)
