"""Three robots on three "hosts": a cut link stops its robot, the others go on, it rejoins.

Each agent runs in its own network namespace with its own address; the router, the world,
the leader and an observer run in the hub namespace (see netns_topology.py). The cut is
`ip link set eth0 down` on the robot's side of its veth, a real partition: no socket is
closed, so only Zenoh's 1 s lease tells either side that the other is gone.
"""

from __future__ import annotations

import itertools
import json
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest
import tomli_w
from netns_topology import HUB_ADDRESS, Host, Testbed
from netns_view import Feed, SwarmView, held

from swarm.config import default_config

pytestmark = [pytest.mark.netns, pytest.mark.timeout(150)]

ROBOTS = ("tb3_1", "tb3_2", "tb3_3")
CUT = "tb3_3"  # not the informed robot: this test is about the partition, not failover
OTHERS = tuple(r for r in ROBOTS if r != CUT)
PORT = 7447  # the hub namespace is ours alone: a fixed port cannot collide
OBSERVER = Path(__file__).with_name("netns_observer.py")
STARTS = {"tb3_1": [0.6, -0.4, 1.5], "tb3_2": [-0.4, -0.1, -1.0], "tb3_3": [-0.2, -1.0, 0.0]}
ACTIVE = ("informed", "consensus")
# rotating-circle: targets on a 0.5 m circle about (0, -0.5), 120 degrees apart, turning.
CENTRE, RADIUS = (0.0, -0.5), 0.5
SPACING = RADIUS * math.sqrt(3)
SHAPE_M = 0.03  # targets' distance from the ideal circle and spacing
CONVERGED_M = 0.03
TRACKING_M = 0.05  # the survivors' bound while one robot is cut off
FRESH_S = 0.3
RATE_HZ = 50.0  # swarm file default control rate


def swarm(*args: str) -> list[str]:
    return [sys.executable, "-m", "swarm", *args]


def active(view: SwarmView, name: str, bound: float) -> bool:
    r = view.robots.get(name)
    return (
        r is not None and r.mode in ACTIVE and r.err < bound and view.last_t - r.state_at < FRESH_S
    )


def in_formation(view: SwarmView, names: tuple[str, ...], bound: float) -> bool:
    """Each robot active and near its target, and the targets on the formation's circle.

    The shape matters: at start-up an agent's target is its own pose (error zero) until
    consensus moves it, so a small error alone does not mean converged.
    """
    if not all(active(view, r, bound) for r in names):
        return False
    targets = [view.robots[r].target for r in names]
    if any(abs(math.dist(t, CENTRE) - RADIUS) > SHAPE_M for t in targets):
        return False
    return all(
        abs(math.dist(a, b) - SPACING) < SHAPE_M for a, b in itertools.combinations(targets, 2)
    )


def alive_count(view: SwarmView, name: str) -> object:
    r = view.robots.get(name)
    return None if r is None else r.status.get("neighbours_alive")


def bus_spec(kind: str, host: Host, tmp: Path) -> str:
    """How a process on `host` joins Zenoh: a client of the hub's router, or a LAN peer.

    Peers find each other by multicast scouting on their namespace interface only, and
    listen on their namespace address only. Gossip is off: with it on (Zenoh 1.10.2), a
    survivor told about the cut-off peer tries to reach it and stops delivering samples
    from everyone else for up to ~10 s (see docs/testing.md).
    """
    if kind == "router":
        return f"client:tcp/{HUB_ADDRESS}:{PORT}"
    path = tmp / f"zenoh-{host.name}.json5"
    if not path.exists():
        config = {
            "mode": "peer",
            "listen": {"endpoints": [f"tcp/{host.address}:0"]},
            "scouting": {
                "multicast": {"enabled": True, "interface": host.iface},
                "gossip": {"enabled": False},
            },
        }
        path.write_text(json.dumps(config, indent=1))
    return str(path)


def start_swarm(bed: Testbed, tmp: Path, kind: str) -> Feed:
    cfg = tmp / "swarm.toml"
    cfg.write_text(tomli_w.dumps(default_config(len(ROBOTS))))
    starts = tmp / "starts.json"
    starts.write_text(json.dumps(STARTS))
    hub = bed.topology.hub
    wait = []
    if kind == "router":
        bed.spawn("router", hub, swarm("router", "--listen", f"tcp/{HUB_ADDRESS}:{PORT}"))
        wait = ["--router", f"{HUB_ADDRESS}:{PORT}"]
    observe = [sys.executable, str(OBSERVER), *wait, "--bus", bus_spec(kind, hub, tmp)]
    obs = bed.spawn("observer", hub, observe, stdout_pipe=True)
    assert obs.stdout is not None
    feed = Feed(obs.stdout, bed.logs / "observer.jsonl")
    feed.wait_for(lambda v: v.ready_at is not None, 30, "the observer", check(bed))

    def common(host: Host) -> list[str]:
        # Namespaced addresses are off loopback, in plain text on purpose (no TLS here).
        return ["--config", str(cfg), "--bus", bus_spec(kind, host, tmp), "--insecure"]

    bed.spawn("world", hub, swarm("world", *common(hub), "--starts", str(starts)))
    bed.spawn("leader", hub, swarm("leader", *common(hub), "--formation", "rotating-circle"))
    for r in ROBOTS:
        host = bed.topology.robot(r)
        bed.spawn(r, host, swarm("agent", *common(host), "--robot", r))
    return feed


def check(bed: Testbed) -> Callable[[], None]:
    def ok() -> None:
        dead = bed.dead()
        if dead:
            logs = {k: (bed.logs / f"{k}.log").read_text()[-2000:] for k in dead}
            raise AssertionError(f"processes exited: {dead}; log tails: {logs}")

    return ok


@pytest.mark.parametrize("kind", ["router", "peers"])
def test_cut_link_stops_the_robot_others_go_on_and_it_rejoins(
    bed: Testbed, tmp_path: Path, kind: str, record_property: Callable[[str, object], None]
) -> None:
    """router: every process a client of the hub's router; peers: multicast-scouted mesh."""
    feed = start_swarm(bed, tmp_path, kind)
    ok = check(bed)
    t0 = time.monotonic()
    feed.wait_for(
        held(
            lambda v: (
                in_formation(v, ROBOTS, CONVERGED_M) and all(alive_count(v, r) == 2 for r in ROBOTS)
            ),
            1.0,
        ),
        60,
        "the three robots to converge",
        ok,
    )
    converged = time.monotonic() - t0
    # The formation turns: the robot must be moving, so that "stopped" below means something.
    feed.wait_for(lambda v: v.robots[CUT].stopped_since is None, 5, f"{CUT} to be moving", ok)

    # ---- cut: nothing reaches or leaves the robot's host ----
    host = bed.topology.robot(CUT)
    feed.read(lambda v: v.mark(OTHERS))
    t_cut = time.monotonic()
    bed.set_link(host, up=False)
    feed.wait_for(
        lambda v: v.robots[CUT].stopped_since is not None, 5, f"{CUT} to stop (world truth)", ok
    )
    t_stop = feed.read(lambda v: v.robots[CUT].stopped_since)
    t_detect = feed.wait_for(
        lambda v: all(alive_count(v, r) == 1 for r in OTHERS),
        10,
        f"the others to see {CUT} gone",
        ok,
    )
    seq0 = feed.read(lambda v: {r: v.robots[r].seq for r in OTHERS})
    feed.wait_for(
        lambda v: all(v.robots[r].seq > seq0[r] + RATE_HZ * 2 for r in OTHERS),
        10,
        "the others to run on for 2 s",
        ok,
    )
    during = feed.read(
        lambda v: {
            "max_err": {r: v.robots[r].max_err for r in OTHERS},
            "mode_at_max_err": {r: v.robots[r].max_err_mode for r in OTHERS},
            "stop_reasons": {r: v.robots[r].status.get("stop_reason") for r in OTHERS},
            "in_formation": in_formation(v, OTHERS, TRACKING_M),
            "cut_stopped_since": v.robots[CUT].stopped_since,
            "cut_silent_s": v.last_t - v.robots[CUT].state_at,
            "world_truth_gap_max_s": v.truth_gap_max,  # reported, for the diagnosis
        }
    )
    # The partition is real: nothing from the cut-off host reached the hub meanwhile.
    assert during["cut_silent_s"] > 2.0, during
    assert during["in_formation"], during
    assert max(during["max_err"].values()) < TRACKING_M, during
    # Still stopped now, and continuously since it stopped: no fresh command got through.
    assert during["cut_stopped_since"] is not None, during
    assert during["cut_stopped_since"] <= t_stop, during

    # ---- heal ----
    t_up = time.monotonic()
    bed.set_link(host, up=True)
    t_seen = feed.wait_for(
        lambda v: all(alive_count(v, r) == 2 for r in OTHERS),
        30,
        f"the others to see {CUT} again",
        ok,
    )
    t_mode = feed.wait_for(
        lambda v: v.robots[CUT].state_at > t_up and v.robots[CUT].mode in ACTIVE,
        30,
        f"{CUT} to be back in the consensus",
        ok,
    )
    t_back = feed.wait_for(
        lambda v: v.robots[CUT].state_at > t_up and in_formation(v, ROBOTS, CONVERGED_M),
        30,
        f"{CUT} to rejoin the formation",
        ok,
    )
    assert feed.read(lambda v: v.bad) == 0
    timings = {
        "converged_s": converged,
        "stop_s": t_stop - t_cut,
        "detect_s": t_detect - t_cut,
        "seen_again_s": t_seen - t_up,
        "mode_back_s": t_mode - t_up,
        "rejoined_s": t_back - t_up,
    }
    rounded = {k: round(x, 2) for k, x in timings.items()}
    record_property("timings", rounded)
    print(f"netns partition timings ({kind}): {json.dumps(rounded)}")
    # Stopping is a safety property: the world's command timeout (0.5 s) plus the truth
    # period bounds it however slowly Zenoh notices the cut.
    assert timings["stop_s"] < 1.0, timings
