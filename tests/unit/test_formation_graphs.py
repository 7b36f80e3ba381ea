"""A formation file's `[graph]` generators (kind) and its default slot assignment from random
starts."""

from __future__ import annotations

import asyncio
import copy
import itertools
import math
import re
from pathlib import Path

import numpy as np
import pytest

from leader.catalog import FormationError, resolve
from leader.gather import GatherRule
from leader.reference import Plan
from leader.runtime import LeaderRuntime
from swarm import graph as graphs
from swarm.bus import MemoryBus
from swarm.config import default_config, parse_config
from swarm.geometry import formation_points
from swarm.protocol import Formation, Keys, decode

RING16 = 'shape = "circle"\nradius = 1.0'
LINE12 = 'shape = "line"\nspacing = 0.4'
# Two tight clusters 4 m apart: the k nearest of every robot are in its own cluster.
CLUSTERS = 'shape = "offsets"\npoints = [[0, 0], [0.3, 0], [0, 0.3], [4, 0], [4.3, 0], [4, 0.3]]'


def names(n: int) -> list[str]:
    return [r["name"] for r in default_config(n)["robots"]]


def formation(
    tmp_path: Path, template: str, graph: str, starts: str = "", gather: str = ""
) -> Path:
    f = tmp_path / "g.toml"
    f.write_text(
        f'[template]\n{template}\n[[segment]]\ntype = "hold"\nduration_s = 5\n'
        f"[graph]\n{graph}\n{starts}\n{gather}\n"
    )
    return f


def edges_of(plan: Plan, robots: list[str]) -> list[tuple[int, int]]:
    assert plan.graph is not None
    index = {r: i for i, r in enumerate(robots)}
    raw = plan.graph["edges"]
    assert isinstance(raw, list)
    return [(index[a], index[b]) for a, b in raw]


def checked(plan: Plan, robots: list[str], informed: list[int]) -> np.ndarray:
    """The plan's adjacency, after the checks every run's graph passes: the swarm file
    accepts it, it is connected and every robot has a path to an informed one."""
    data = copy.deepcopy(default_config(len(robots)))
    assert plan.graph is not None
    data["graph"] = plan.graph
    cfg = parse_config(data, plan.name)
    assert cfg.unreachable_indices() == []
    assert cfg.graph.informed == [robots[i - 1] for i in informed]
    a = graphs.adjacency(len(robots), edges_of(plan, robots))
    assert graphs.is_connected(a)
    assert graphs.reachable(a, [i - 1 for i in informed]) == set(range(len(robots)))
    return a


def test_a_ring_lattice_has_degree_2k_around_the_agents(tmp_path: Path) -> None:
    robots = names(16)
    f = formation(tmp_path, RING16, 'kind = "ring_lattice"\nk = 2\ninformed = [1]')
    plan = resolve(str(f), robots)
    a = checked(plan, robots, [1])
    assert graphs.degree(a).tolist() == [4.0] * 16
    for i in range(16):  # agent order around the ring, as the circle template lays them
        assert set(graphs.neighbours(a, i)) == {(i + d) % 16 for d in (-2, -1, 1, 2)}
    assert any("ring lattice, k = 2 on each side: 32 edges, degree 4" in n for n in plan.notes)


@pytest.mark.parametrize(("template", "n"), [(RING16, 16), (LINE12, 12)])
@pytest.mark.parametrize("k", [1, 2, 3])
def test_k_nearest_links_each_robot_to_its_k_nearest_in_the_template(
    tmp_path: Path, template: str, n: int, k: int
) -> None:
    robots = names(n)
    f = formation(tmp_path, template, f'kind = "k_nearest"\nk = {k}\ninformed = [1, 2]')
    plan = resolve(str(f), robots)
    a = checked(plan, robots, [1, 2])
    pts = np.array([plan.offsets[r] for r in robots])
    dist = np.linalg.norm(pts[:, None] - pts[None, :], axis=-1)
    kth = [np.sort(dist[i][np.arange(n) != i])[k - 1] for i in range(n)]
    for i in range(n):
        mine = set(graphs.neighbours(a, i))
        assert len(mine) >= k
        # Every robot nearer than its k-th nearest is a neighbour (ties at the k-th may go
        # either way) ...
        assert {j for j in range(n) if j != i and dist[i, j] < kth[i] - 1e-9} <= mine
    # ... and no edge is longer than either end's k-th nearest (these templates need no bridge).
    for i, j in edges_of(plan, robots):
        assert dist[i, j] <= max(kth[i], kth[j]) + 1e-9
    # Sparse: at most k n edges (each robot adds at most k), whatever the swarm's size.
    assert len(edges_of(plan, robots)) <= k * n


def test_k_nearest_bridges_clusters_and_reaches_the_informed_one(tmp_path: Path) -> None:
    robots = names(6)
    f = formation(tmp_path, CLUSTERS, 'kind = "k_nearest"\nk = 2\ninformed = [1]')
    plan = resolve(str(f), robots)
    a = checked(plan, robots, [1])
    across = [(i, j) for i, j in edges_of(plan, robots) if (i < 3) != (j < 3)]
    assert across == [(1, 3)]  # the shortest link between them, 3.7 m
    assert graphs.reachable(a, [0]) == set(range(6))


def test_delaunay_of_a_ring_keeps_every_neighbour_pair(tmp_path: Path) -> None:
    robots = names(16)
    f = formation(tmp_path, RING16, 'kind = "delaunay"\ninformed = "all"')
    plan = resolve(str(f), robots)
    a = checked(plan, robots, list(range(1, 17)))
    for i in range(16):
        assert a[i, (i + 1) % 16] == 1.0
    # A triangulation of n points: planar, at most 3 n - 6 edges.
    assert len(edges_of(plan, robots)) <= 3 * 16 - 6
    assert any("Delaunay triangulation of the template" in n for n in plan.notes)


def test_delaunay_of_a_line_is_the_chain_along_it(tmp_path: Path) -> None:
    robots = names(12)
    f = formation(tmp_path, LINE12, 'kind = "delaunay"\ninformed = [6]')
    plan = resolve(str(f), robots)
    checked(plan, robots, [6])
    assert sorted(edges_of(plan, robots)) == list(itertools.pairwise(range(12)))


def test_delaunay_of_scattered_offsets_is_scipys_triangulation(tmp_path: Path) -> None:
    rng = np.random.default_rng(4)
    pts = rng.uniform(-3, 3, size=(30, 2)).round(3)
    points = ", ".join(f"[{x}, {y}]" for x, y in pts)
    robots = names(30)
    f = formation(
        tmp_path, f'shape = "offsets"\npoints = [{points}]', 'kind = "delaunay"\ninformed = [30]'
    )
    a = checked(resolve(str(f), robots), robots, [30])
    from scipy.spatial import Delaunay

    want = np.zeros((30, 30))
    for tri in Delaunay(pts).simplices:
        for i, j in itertools.combinations(tri, 2):
            want[i, j] = want[j, i] = 1.0
    np.testing.assert_array_equal(a, want)


def test_the_old_forms_still_mean_what_they_did(tmp_path: Path) -> None:
    robots = names(4)
    old = resolve(str(formation(tmp_path, RING16, "p = 0.6\nseed = 5\ninformed = [1]")), robots)
    new = resolve(
        str(formation(tmp_path, RING16, 'kind = "erdos_renyi"\np = 0.6\nseed = 5\ninformed = [1]')),
        robots,
    )
    assert old.graph == new.graph == {"random": {"p": 0.6, "seed": 5}, "informed": ["tb3_1"]}
    edges = "edges = [[1, 2], [2, 3], [3, 4]]\ninformed = [1]"
    old = resolve(str(formation(tmp_path, RING16, edges)), robots)
    new = resolve(str(formation(tmp_path, RING16, f'kind = "edges"\n{edges}')), robots)
    assert old.graph == new.graph
    assert old.graph is not None and old.graph["edges"] == [
        ["tb3_1", "tb3_2"],
        ["tb3_2", "tb3_3"],
        ["tb3_3", "tb3_4"],
    ]


@pytest.mark.parametrize(
    ("graph", "n", "message"),
    [
        ('kind = "k_nearest"\nk = 3', 3, "graph.k: 3 neighbours need at least 4 robots, got 3"),
        ('kind = "k_nearest"\nk = 1', 1, "graph.k: 1 neighbour needs at least 2 robots, got 1"),
        (
            'kind = "ring_lattice"\nk = 3',
            6,
            "graph.k: 3 on each side of the ring needs at least 7 robots, got 6",
        ),
        ('kind = "k_nearest"', 4, "graph: kind = 'k_nearest' needs k"),
        ('kind = "ring_lattice"\nk = 0', 4, "graph.k: Input should be greater than or equal to 1"),
        ('kind = "delaunay"\nk = 2', 4, "graph: kind = 'delaunay' takes no k"),
        ('kind = "ring_lattice"\nk = 1\np = 0.5', 4, "graph: kind = 'ring_lattice' takes no p"),
        ('kind = "erdos_renyi"\np = 0.5', 4, "graph: kind = 'erdos_renyi' needs seed"),
        ('kind = "edges"', 4, "graph: kind = 'edges' needs edges"),
        ("k = 2", 4, 'graph: k goes with kind = "ring_lattice" or "k_nearest"'),
        ('kind = "star"', 4, "graph.kind: Input should be 'erdos_renyi'"),
        ("", 4, "graph: give either p and seed, or edges, or a kind"),
    ],
)
def test_a_bad_graph_names_the_field_and_the_reason(
    tmp_path: Path, graph: str, n: int, message: str
) -> None:
    f = formation(tmp_path, RING16, f"{graph}\ninformed = [1]")
    with pytest.raises(FormationError, match=re.escape(message)):
        resolve(str(f), names(n))


def test_generated_graphs_still_refuse_a_missing_informed_agent(tmp_path: Path) -> None:
    f = formation(tmp_path, RING16, 'kind = "delaunay"\ninformed = [9]')
    with pytest.raises(FormationError, match=re.escape("graph.informed: agent 9 does not exist")):
        resolve(str(f), names(8))


# Slot assignment from random starts.


def test_random_starts_without_gather_assign_slots_by_the_default_rule(tmp_path: Path) -> None:
    for starts in ("", '[starts]\nkind = "random"'):
        f = formation(tmp_path, RING16, 'kind = "delaunay"\ninformed = [1]', starts)
        assert resolve(str(f), names(4)).gather == GatherRule()


def test_starts_the_file_gives_keep_no_gathering(tmp_path: Path) -> None:
    for starts in ('[starts]\nkind = "initial"', '[starts]\nkind = "final"'):
        f = formation(tmp_path, RING16, 'kind = "delaunay"\ninformed = [1]', starts)
        assert resolve(str(f), names(4)).gather is None


def test_a_file_opts_out_of_the_assignment(tmp_path: Path) -> None:
    f = formation(
        tmp_path, RING16, "p = 0.6\nseed = 5\ninformed = [1]", "", "[gather]\nassign = false"
    )
    gather = resolve(str(f), names(4)).gather
    assert gather is not None and not gather.assign


def first_template(
    plan: Plan, robots: list[str], positions: dict[str, tuple[float, float]]
) -> Formation:
    """The template the leader publishes once it has every robot's pose."""

    async def main() -> Formation:
        bus = MemoryBus()
        keys = Keys("t")
        got: list[Formation] = []
        bus.subscribe(keys.leader_formation, lambda k, p: got.append(decode(p, Formation)))
        rt = LeaderRuntime(bus, keys, plan, robots, 20.0, wait_for_robots=False)
        for r, (x, y) in positions.items():
            rt.positions[r] = (x, y, 0.0)
        rt.tick(0.0)
        await asyncio.sleep(0)
        await bus.close()
        assert got, "no template published"
        return got[0]

    return asyncio.run(main())


def test_the_leader_gives_the_nearest_slots_unless_the_file_opts_out(tmp_path: Path) -> None:
    robots = names(8)
    graph = 'kind = "ring_lattice"\nk = 1\ninformed = [1]'
    plan = resolve(str(formation(tmp_path, RING16, graph)), robots)
    xi0 = plan.reference.sample(0.0).xi
    # Robot i stands 0.2 m from the slot the file gives robot i + 3: half the ring away.
    shifted = {
        r: tuple(formation_points(xi0, np.array([plan.offsets[robots[(i + 3) % 8]]]))[0] + 0.2)
        for i, r in enumerate(robots)
    }
    positions = {r: (float(p[0]), float(p[1])) for r, p in shifted.items()}
    assigned = first_template(plan, robots, positions)
    for i, r in enumerate(robots):
        assert assigned.offsets[r] == pytest.approx(plan.offsets[robots[(i + 3) % 8]])

    opted = resolve(str(formation(tmp_path, RING16, graph, "", "[gather]\nassign = false")), robots)
    in_order = first_template(opted, robots, positions)
    for r in robots:
        assert in_order.offsets[r] == pytest.approx(opted.offsets[r])
    assert math.hypot(*opted.offsets[robots[0]]) == pytest.approx(1.0)
