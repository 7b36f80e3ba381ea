"""One source of defaults: every component's parameters default to what a default swarm file
gives the running processes, and every swarm-file field reaches the component it configures.

A literal default typed into a component class (instead of read from `swarm.config`) makes
the component's default and the running robot's value two numbers that can drift apart;
these tests fail as soon as they differ.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
import tomllib
from pathlib import Path
from typing import Any

import pytest

from agent import consensus
from agent.estimator import FilterConfig
from agent.runtime import AgentRuntime
from agent.safety import MotionTracker, SafetyParams
from agent.tracking import MoveToPoseGains, TrackGains
from leader.avoid import AvoidRule
from leader.feasibility import ACCEL_SHARE, Limits
from leader.pace import PaceRule
from leader.runtime import LeaderRuntime
from swarm import config
from swarm.bus import MemoryBus
from swarm.config import (
    EstimatorSection,
    SwarmConfig,
    TrajectoryGains,
    default_config,
    parse_config,
)
from tb3_driver.base import Watchdog
from tb3_driver.cli import DrivePlan
from tb3_driver.sim import SimDriver

# What `swarm agent` and `swarm leader` run with when the swarm file sets nothing but robots.
SHIPPED: SwarmConfig = parse_config(default_config(3))


def running_agent(config: SwarmConfig) -> AgentRuntime:
    bus = MemoryBus()
    return AgentRuntime(bus, config, "tb3_1", SimDriver("tb3_1", bus, config.name))


def parameter_default(fn: Any, name: str) -> Any:
    return inspect.signature(fn).parameters[name].default


def test_the_agents_parameters_default_to_what_a_default_swarm_file_gives_it() -> None:
    agent = running_agent(SHIPPED)
    assert agent.safety == SafetyParams()
    assert agent.pose_filter.cfg == FilterConfig()
    assert agent.track_gains == TrackGains()
    assert agent.mtp_gains == MoveToPoseGains()
    assert agent.motion.window_s == parameter_default(MotionTracker, "window_s")
    assert agent.motion.look_ahead_m == SafetyParams().look_ahead_m
    assert SHIPPED.control.self_weight == consensus.SELF_WEIGHT
    assert parameter_default(consensus.consensus_step, "self_weight") == (
        SHIPPED.control.self_weight
    )


def test_the_safety_filter_runs_the_swarm_files_look_ahead() -> None:
    # The figure bench/results/safety.md and docs quote: 3 cm ahead of the axle.
    assert SafetyParams().look_ahead_m == SHIPPED.safety.look_ahead_m == 0.03


def test_the_leaders_parameters_default_to_what_a_default_swarm_file_gives_it() -> None:
    assert PaceRule.from_config(SHIPPED) == PaceRule()
    assert AvoidRule.from_config(SHIPPED) == AvoidRule()
    assert parameter_default(LeaderRuntime, "rate_hz") == SHIPPED.leader.rate_hz
    assert parameter_default(LeaderRuntime, "pose_fresh_s") == SHIPPED.timeouts.pose_s
    lim = SHIPPED.limits
    assert Limits() == Limits(
        max_wheel_mps=lim.max_wheel_speed_mps,
        half_track_m=lim.wheel_separation_m / 2,
        max_accel_mps2=ACCEL_SHARE * lim.max_linear_accel_mps2,
        max_angular_accel_radps2=ACCEL_SHARE * lim.max_angular_accel_radps2,
    )


def test_the_drivers_watchdog_defaults_to_the_swarm_files() -> None:
    assert parameter_default(Watchdog, "timeout_s") == SHIPPED.timeouts.watchdog_s
    plan = DrivePlan(driver="sim", robot="tb3", v=0.0, w=0.0, duration_s=1.0, rate_hz=20.0)
    assert plan.watchdog_s == SHIPPED.timeouts.watchdog_s


def test_every_estimator_field_of_the_swarm_file_reaches_the_filter() -> None:
    # max_latency_s bounds the stamp correction in the runtime, not in the filter.
    from_file = set(EstimatorSection.model_fields) - {"max_latency_s"}
    assert {f.name for f in dataclasses.fields(FilterConfig)} == from_file | {"gap_limit_s"}


def test_every_gain_of_the_swarm_file_reaches_the_tracker() -> None:
    assert {f.name for f in dataclasses.fields(TrackGains)} == set(TrajectoryGains.model_fields)
    assert {f.name for f in dataclasses.fields(MoveToPoseGains)} == set(
        config.MoveToPoseGains.model_fields
    )


def with_sections(**sections: dict[str, Any]) -> SwarmConfig:
    data = default_config(3)
    data.update(sections)
    return parse_config(data)


@pytest.mark.parametrize(
    ("section", "values"),
    [
        (
            "safety",
            {
                "look_ahead_m": 0.04,
                "min_distance_m": 0.25,
                "gamma": 3.0,
                "sensing_range_m": 1.2,
                "deadlock_ratio": 0.4,
                "escape_angle_deg": 60.0,
                "velocity_window_s": 0.2,
            },
        ),
        ("estimator", {"history_s": 0.3, "gate_chi2": 20.0, "max_speed_mps": 0.25}),
        ("timeouts", {"pose_s": 0.6}),
        ("limits", {"max_wheel_speed_mps": 0.2, "max_linear_mps": 0.2}),
    ],
)
def test_a_swarm_files_values_reach_the_running_agent(
    section: str, values: dict[str, float]
) -> None:
    agent = running_agent(with_sections(**{section: values}))
    got: dict[str, float] = {}
    if section == "safety":
        got = {
            "look_ahead_m": agent.safety.look_ahead_m,
            "min_distance_m": agent.safety.min_distance_m,
            "gamma": agent.safety.gamma,
            "sensing_range_m": agent.safety.sensing_range_m,
            "deadlock_ratio": agent.safety.deadlock_ratio,
            "escape_angle_deg": math.degrees(agent.safety.escape_angle_rad),
            "velocity_window_s": agent.motion.window_s,
        }
    elif section == "estimator":
        got = {k: getattr(agent.pose_filter.cfg, k) for k in values}
    elif section == "timeouts":
        got = {"pose_s": agent.pose_filter.cfg.gap_limit_s}
    else:
        got = {
            "max_wheel_speed_mps": agent.safety.limits.max_wheel_speed_mps,
            "max_linear_mps": agent.safety.limits.max_linear_mps,
        }
    assert got == pytest.approx(values)


def test_a_swarm_files_values_reach_the_leader() -> None:
    cfg = with_sections(
        leader={"hold_after_s": 0.05, "hold_ramp_s": 0.3, "hold_give_up_s": 4.0},
        safety={"min_distance_m": 0.3},
        limits={"max_wheel_speed_mps": 0.2},
    )
    assert PaceRule.from_config(cfg) == PaceRule(0.05, 0.3, 4.0, 1.0)
    rule = AvoidRule.from_config(cfg)
    assert rule.clearance_m > 0.3
    assert rule.max_speed_mps < 0.2
    assert rule.clearance_m - 0.3 == pytest.approx(AvoidRule().clearance_m - 0.22)


def same_values(given: dict[str, Any], shown: dict[str, Any], shipped: dict[str, Any]) -> list[str]:
    """The keys of `given` whose validated value differs from the shipped default."""
    wrong = []
    for key, value in given.items():
        if isinstance(value, dict):
            wrong += [f"{key}.{k}" for k in same_values(value, shown[key], shipped[key])]
        elif isinstance(shipped[key], float):
            if shown[key] != pytest.approx(shipped[key], rel=1e-3):
                wrong.append(key)
        elif shown[key] != shipped[key]:
            wrong.append(key)
    return wrong


def test_the_documented_swarm_file_shows_the_shipped_defaults() -> None:
    # docs/config.md's example sets every section's values to their defaults.
    doc = (Path(__file__).resolve().parents[2] / "docs" / "config.md").read_text()
    example = tomllib.loads(doc.split("```toml\n", 1)[1].split("```", 1)[0])
    documented = parse_config(example).model_dump()
    sections = {k: v for k, v in example.items() if k not in {"name", "robots", "graph"}}
    assert sections, "the example shows no section"
    assert same_values(sections, documented, SHIPPED.model_dump()) == []
