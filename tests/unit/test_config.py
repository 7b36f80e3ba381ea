"""The swarm file: valid files load, every bad one fails with the field and the reason."""

from __future__ import annotations

import copy
import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import tomli_w
from typer.testing import CliRunner

from swarm import graph
from swarm.cli import app
from swarm.config import ConfigError, default_config, load_config, parse_config


def base(n: int = 4) -> dict[str, Any]:
    return default_config(n)


def problem(mutate: Callable[[dict[str, Any]], None], n: int = 4) -> str:
    data = copy.deepcopy(base(n))
    mutate(data)
    with pytest.raises(ConfigError) as info:
        parse_config(data)
    return str(info.value)


def test_default_config_is_valid_with_the_report_gains() -> None:
    cfg = parse_config(base(4))
    assert cfg.robot_names == ["tb3_1", "tb3_2", "tb3_3", "tb3_4"]
    assert cfg.edges_by_name() == [
        ("tb3_1", "tb3_2"),
        ("tb3_2", "tb3_3"),
        ("tb3_3", "tb3_4"),
        ("tb3_4", "tb3_1"),
    ]
    assert cfg.is_informed("tb3_1") and not cfg.is_informed("tb3_2")
    assert cfg.neighbours_of("tb3_1") == ["tb3_2", "tb3_4"]
    assert cfg.control.rate_hz == 50.0
    mtp = cfg.control.move_to_pose  # the report's Table 4.3
    assert (mtp.k_rho, mtp.k_alpha, mtp.k_beta) == (0.8, 5.0, -2.5)
    assert mtp.position_tolerance_m == 0.1
    assert mtp.heading_tolerance_rad == pytest.approx(math.radians(5))
    assert cfg.robot("tb3_2").rigid_body_id == 2
    assert cfg.robot("tb3_2").driver == "sim"


@pytest.mark.parametrize("n", [1, 2, 3, 8])
def test_default_config_of_any_size_is_valid_and_connected(n: int) -> None:
    cfg = parse_config(base(n))
    assert len(cfg.robot_names) == n
    assert cfg.unreachable_indices() == []


def test_unknown_robot_lookup_names_the_robot() -> None:
    cfg = parse_config(base(2))
    with pytest.raises(ConfigError, match="tb3_9"):
        cfg.robot("tb3_9")


def test_random_graph_generator_is_used_and_seeded() -> None:
    data = base(6)
    data["graph"] = {"random": {"p": 1.0, "seed": 3}, "informed": ["tb3_1"]}
    assert len(parse_config(data).edge_indices()) == 15
    seed = next(
        s
        for s in range(100)
        if graph.is_connected(graph.adjacency(6, graph.erdos_renyi(6, 0.5, s)))
    )
    data["graph"] = {"random": {"p": 0.5, "seed": seed}, "informed": ["tb3_1"]}
    cfg = parse_config(data)
    assert cfg.edge_indices() == graph.erdos_renyi(6, 0.5, seed)
    assert cfg.edge_indices() != graph.erdos_renyi(6, 0.5, seed + 1)
    names = cfg.robot_names
    assert cfg.neighbours_of("tb3_1") == [names[j] for j in graph.neighbours(cfg.adjacency, 0)]


def test_random_graph_leaving_a_robot_alone_is_rejected() -> None:
    data = base(4)
    data["graph"] = {"random": {"p": 0.0, "seed": 1}, "informed": ["tb3_1"]}
    with pytest.raises(ConfigError, match="no path to an informed robot"):
        parse_config(data)


@pytest.mark.parametrize(
    ("gains", "field", "reason"),
    [
        ({"k_rho": -0.5}, "control.move_to_pose", "k_rho must be > 0 (report eq. 3.10)"),
        ({"k_rho": 0.0}, "control.move_to_pose", "k_rho must be > 0"),
        ({"k_beta": 1.0}, "control.move_to_pose", "k_beta must be < 0 (report eq. 3.11)"),
        ({"k_beta": 0.0}, "control.move_to_pose", "k_beta must be < 0"),
        ({"k_alpha": 0.5}, "control.move_to_pose", "k_alpha - k_rho must be > 0 (report eq. 3.12)"),
        ({"k_alpha": 0.8}, "control.move_to_pose", "k_alpha - k_rho must be > 0"),
    ],
)
def test_unstable_move_to_pose_gains_are_rejected(
    gains: dict[str, float], field: str, reason: str
) -> None:
    text = problem(lambda d: d.update(control={"move_to_pose": gains}))
    assert field in text
    assert reason in text


def test_several_gain_violations_are_all_reported() -> None:
    text = problem(lambda d: d.update(control={"move_to_pose": {"k_rho": -1.0, "k_beta": 2.0}}))
    assert "3.10" in text and "3.11" in text


def test_kappa_dt_too_large_is_rejected() -> None:
    text = problem(lambda d: d.update(control={"kappa": 15.0, "rate_hz": 50.0}))
    assert "control" in text and "kappa * dt = 0.30" in text
    # The same kappa passes at a rate that makes kappa * dt small enough.
    data = base()
    data["control"] = {"kappa": 15.0, "rate_hz": 100.0}
    assert parse_config(data).control.kappa == 15.0


@pytest.mark.parametrize(
    ("control", "field"),
    [
        ({"rate_hz": 5.0}, "control.rate_hz"),
        ({"rate_hz": 500.0}, "control.rate_hz"),
        ({"kappa": -1.0}, "control.kappa"),
        ({"kappa": math.nan}, "control.kappa"),
        ({"tracker": "pid"}, "control.tracker"),
        ({"trajectory": {"hold_enter_m": 0.02, "hold_exit_m": 0.01}}, "control.trajectory"),
    ],
)
def test_bad_control_values_name_the_field(control: dict[str, Any], field: str) -> None:
    assert field in problem(lambda d: d.update(control=control))


def test_unknown_informed_robot_is_rejected() -> None:
    text = problem(lambda d: d["graph"].update(informed=["tb3_9"]))
    assert "graph.informed" in text and "'tb3_9' is not in [[robots]]" in text


def test_empty_informed_set_is_rejected() -> None:
    assert "graph.informed" in problem(lambda d: d["graph"].update(informed=[]))


def test_unreachable_robot_is_rejected_by_name() -> None:
    text = problem(lambda d: d["graph"].update(edges=[["tb3_1", "tb3_2"], ["tb3_3", "tb3_4"]]))
    assert "graph" in text
    assert "['tb3_3', 'tb3_4'] have no path to an informed robot" in text


def test_a_robot_with_no_edges_at_all_is_unreachable() -> None:
    text = problem(lambda d: d["graph"].update(edges=[["tb3_1", "tb3_2"]]), n=3)
    assert "['tb3_3']" in text


def test_duplicate_names_are_rejected() -> None:
    text = problem(lambda d: d["robots"].append({"name": "tb3_2"}))
    assert "robots: duplicate names ['tb3_2']" in text


def test_edges_to_unknown_robots_and_self_loops_are_rejected() -> None:
    assert "graph.edges: robot 'ghost'" in problem(
        lambda d: d["graph"]["edges"].append(["tb3_1", "ghost"])
    )
    assert "graph.edges: self-loop on 'tb3_2'" in problem(
        lambda d: d["graph"]["edges"].append(["tb3_2", "tb3_2"])
    )


def test_edges_and_random_together_are_rejected() -> None:
    text = problem(lambda d: d["graph"].update(random={"p": 0.5, "seed": 1}))
    assert "graph" in text and "exactly one of 'edges' or 'random'" in text


@pytest.mark.parametrize(
    ("mutate", "field"),
    [
        (lambda d: d["robots"][1].update(name="tb3 2"), "robots.1.name"),
        (lambda d: d["robots"][1].update(name="tb3/2"), "robots.1.name"),
        (lambda d: d["robots"][0].update(rigid_body_id=-1), "robots.0.rigid_body_id"),
        (lambda d: d["robots"][0].update(driver=""), "robots.0.driver"),
        (lambda d: d["robots"][0].update(colour="red"), "robots.0.colour"),
        (lambda d: d.update(robots=[]), "robots"),
        (lambda d: d.update(name="my swarm"), "name"),
        (lambda d: d.update(extra=1), "extra"),
        (lambda d: d.update(limits={"max_wheel_speed_mps": 0.0}), "limits.max_wheel_speed_mps"),
        (lambda d: d.update(timeouts={"watchdog_s": -1.0}), "timeouts.watchdog_s"),
        (lambda d: d.update(world={"rate_hz": 10.0}), "world.rate_hz"),
        (lambda d: d.update(leader={"rate_hz": 5.0}), "leader.rate_hz"),
        (lambda d: d["graph"].update(random={"p": 2.0, "seed": 1}, edges=None), "graph.random.p"),
    ],
)
def test_bad_values_name_the_field(mutate: Callable[[dict[str, Any]], None], field: str) -> None:
    text = problem(mutate)
    assert f"swarm file: {field}:" in text


def test_every_problem_gets_its_own_line() -> None:
    def two(d: dict[str, Any]) -> None:
        d["control"] = {"rate_hz": 1.0}
        d["limits"] = {"max_linear_mps": -1.0}

    lines = problem(two).splitlines()
    assert len(lines) == 2
    assert any("control.rate_hz" in line for line in lines)
    assert any("limits.max_linear_mps" in line for line in lines)


def test_config_is_immutable() -> None:
    cfg = parse_config(base(2))
    with pytest.raises(ValueError):
        cfg.name = "other"


# ---- files ----


def write(path: Path, data: dict[str, Any]) -> Path:
    path.write_text(tomli_w.dumps(data))
    return path


def test_load_config_reads_toml(tmp_path: Path) -> None:
    cfg = load_config(write(tmp_path / "swarm.toml", base(3)))
    assert cfg.robot_names == ["tb3_1", "tb3_2", "tb3_3"]


def test_load_config_errors_name_the_file(tmp_path: Path) -> None:
    data = base(3)
    data["graph"]["informed"] = ["nobody"]
    path = write(tmp_path / "bad.toml", data)
    with pytest.raises(ConfigError, match=r"bad\.toml.*graph\.informed"):
        load_config(path)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="no such file"):
        load_config(tmp_path / "absent.toml")


def test_non_toml_text_file(tmp_path: Path) -> None:
    path = tmp_path / "notes.toml"
    path.write_text("robots = [ this is not toml\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(path)


def test_binary_file_is_a_config_error(tmp_path: Path) -> None:
    path = tmp_path / "image.toml"
    path.write_bytes(b"\x89PNG\r\n\x1a\n\xff\xfe\x00\x00")
    with pytest.raises(ConfigError, match=r"image\.toml"):
        load_config(path)


def test_directory_is_a_config_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError):
        load_config(tmp_path)


# ---- swarm check-config ----


def test_check_config_prints_a_json_summary(tmp_path: Path) -> None:
    path = write(tmp_path / "good.toml", base(3))
    result = CliRunner().invoke(app, ["check-config", str(path)])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert summary == {
        "swarm": "default",
        "robots": ["tb3_1", "tb3_2", "tb3_3"],
        "edges": [["tb3_1", "tb3_2"], ["tb3_2", "tb3_3"], ["tb3_3", "tb3_1"]],
        "informed": ["tb3_1"],
        "control_rate_hz": 50.0,
        "tracker": "trajectory",
    }


def test_check_config_fails_with_the_field_on_a_bad_file(tmp_path: Path) -> None:
    data = base(3)
    data["control"] = {"move_to_pose": {"k_beta": 1.0}}
    path = write(tmp_path / "bad.toml", data)
    result = CliRunner().invoke(app, ["check-config", str(path)])
    assert result.exit_code == 1
    assert result.stdout == ""
    assert "control.move_to_pose: k_beta must be < 0 (report eq. 3.11)" in result.stderr


@pytest.mark.parametrize("content", [None, "not = [toml"], ids=["missing", "not-toml"])
def test_check_config_fails_cleanly_on_missing_or_broken_files(
    tmp_path: Path, content: str | None
) -> None:
    path = tmp_path / "swarm.toml"
    if content is not None:
        path.write_text(content)
    result = CliRunner().invoke(app, ["check-config", str(path)])
    assert result.exit_code == 1
    assert result.exception is None or isinstance(result.exception, SystemExit)
    assert "swarm.toml" in result.stderr


def test_check_config_fails_cleanly_on_a_binary_file(tmp_path: Path) -> None:
    path = tmp_path / "image.toml"
    path.write_bytes(b"\x89PNG\r\n\x1a\n\xff\xfe")
    result = CliRunner().invoke(app, ["check-config", str(path)])
    assert result.exit_code == 1
    assert isinstance(result.exception, SystemExit)
    assert "image.toml" in result.stderr


def test_the_leader_must_be_at_rest_before_a_blind_robot_stops() -> None:
    def slow_leader(data: dict[str, Any]) -> None:
        data["leader"] = {"hold_after_s": 0.2, "hold_ramp_s": 0.4}

    message = problem(slow_leader)
    assert "leader.hold_after_s + leader.hold_ramp_s" in message and "timeouts.pose_s" in message
    data = base(4)
    slow_leader(data)
    data["timeouts"] = {"pose_s": 0.8}
    assert parse_config(data).leader.hold_after_s == 0.2


def test_an_arena_is_optional_and_names_its_bad_fields() -> None:
    data = default_config(2)
    assert parse_config(data).arena is None
    data["arena"] = {
        "x_min": -2.0,
        "x_max": 2.0,
        "y_min": -1.0,
        "y_max": 1.0,
        "circles": [{"center": [0.5, 0.0], "radius_m": 0.1}],
        "polygons": [{"points": [[0, 0], [1, 0], [1, 1]]}],
    }
    arena = parse_config(data).arena
    assert arena is not None and arena.contains(1.9, 0.0) and not arena.contains(1.9, 0.0, 0.2)
    data["arena"]["y_max"] = -1.0
    with pytest.raises(ConfigError, match=r"arena: bounds need"):
        parse_config(data)
    data["arena"]["y_max"] = 1.0
    data["arena"]["polygons"] = [{"points": [[0, 0], [1, 1], [2, 2]]}]
    with pytest.raises(ConfigError, match=r"arena\.polygons\.0: polygon has no area"):
        parse_config(data)
    data["arena"]["polygons"] = []
    data["arena"]["circles"] = [{"center": [0, 0], "radius_m": -1}]
    with pytest.raises(ConfigError, match=r"arena\.circles\.0\.radius_m"):
        parse_config(data)
