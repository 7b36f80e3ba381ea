"""Graph algebra: adjacency, degree, Laplacian, reachability, connectivity, Erdős–Rényi."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from swarm import graph


@st.composite
def random_graphs(draw: st.DrawFn, max_n: int = 9) -> tuple[int, list[tuple[int, int]]]:
    n = draw(st.integers(1, max_n))
    pairs = [(i, j) for i in range(n) for j in range(i + 1, n)]
    keep = draw(st.lists(st.booleans(), min_size=len(pairs), max_size=len(pairs)))
    return n, [p for p, k in zip(pairs, keep, strict=True) if k]


def test_adjacency_of_a_path() -> None:
    a = graph.adjacency(3, [(0, 1), (2, 1)])
    assert a.tolist() == [[0, 1, 0], [1, 0, 1], [0, 1, 0]]
    assert graph.degree(a).tolist() == [1, 2, 1]
    assert graph.laplacian(a).tolist() == [[1, -1, 0], [-1, 2, -1], [0, -1, 1]]
    assert graph.neighbours(a, 1) == [0, 2]
    assert graph.neighbours(a, 0) == [1]


def test_duplicate_edges_count_once() -> None:
    a = graph.adjacency(2, [(0, 1), (1, 0), (0, 1)])
    assert a.tolist() == [[0, 1], [1, 0]]


@pytest.mark.parametrize(
    ("edge", "match"), [((1, 1), "self-loop"), ((0, 3), "outside"), ((-1, 0), "outside")]
)
def test_bad_edges_are_rejected(edge: tuple[int, int], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        graph.adjacency(3, [edge])


@settings(max_examples=200, deadline=None)
@given(random_graphs())
def test_laplacian_properties(g: tuple[int, list[tuple[int, int]]]) -> None:
    n, edges = g
    a = graph.adjacency(n, edges)
    lap = graph.laplacian(a)
    assert np.array_equal(a, a.T)
    assert np.allclose(lap.sum(axis=1), 0.0)
    assert np.all(np.linalg.eigvalsh(lap) > -1e-9)  # positive semi-definite
    assert graph.degree(a).sum() == 2 * len(set(edges))


@settings(max_examples=300, deadline=None)
@given(random_graphs())
def test_fiedler_value_is_positive_exactly_when_connected(
    g: tuple[int, list[tuple[int, int]]],
) -> None:
    n, edges = g
    a = graph.adjacency(n, edges)
    connected = graph.is_connected(a)
    assert connected == (len(graph.reachable(a, [0])) == n)
    if n >= 2:
        assert (graph.algebraic_connectivity(a) > 1e-9) == connected
    # Count components by repeated reachability: connected iff there is one.
    left, components = set(range(n)), 0
    while left:
        left -= graph.reachable(a, [min(left)])
        components += 1
    assert connected == (components == 1)


def test_reachable_from_several_sources() -> None:
    a = graph.adjacency(5, [(0, 1), (3, 4)])
    assert graph.reachable(a, [0]) == {0, 1}
    assert graph.reachable(a, [0, 4]) == {0, 1, 3, 4}
    assert graph.reachable(a, [2]) == {2}
    assert not graph.is_connected(a)


def test_trivial_graphs() -> None:
    assert graph.is_connected(graph.adjacency(0, []))
    assert graph.is_connected(graph.adjacency(1, []))
    assert graph.algebraic_connectivity(graph.adjacency(1, [])) == 0.0


def test_algebraic_connectivity_of_known_graphs() -> None:
    n = 5
    complete = graph.adjacency(n, [(i, j) for i in range(n) for j in range(i + 1, n)])
    assert graph.algebraic_connectivity(complete) == pytest.approx(n)
    path = graph.adjacency(n, [(i, i + 1) for i in range(n - 1)])
    assert graph.algebraic_connectivity(path) == pytest.approx(2 * (1 - np.cos(np.pi / n)))


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 12), st.floats(0.0, 1.0), st.integers(0, 2**32))
def test_erdos_renyi_is_deterministic_and_simple(n: int, p: float, seed: int) -> None:
    edges = graph.erdos_renyi(n, p, seed)
    assert edges == graph.erdos_renyi(n, p, seed)
    assert all(0 <= i < j < n for i, j in edges)
    assert len(set(edges)) == len(edges)


def test_erdos_renyi_extremes_and_validation() -> None:
    assert graph.erdos_renyi(6, 0.0, 1) == []
    assert len(graph.erdos_renyi(6, 1.0, 1)) == 15
    with pytest.raises(ValueError, match="probability"):
        graph.erdos_renyi(4, 1.5, 0)
    with pytest.raises(ValueError, match="probability"):
        graph.erdos_renyi(4, -0.1, 0)
    # Different seeds give different graphs (for a graph with many possible edges).
    assert graph.erdos_renyi(20, 0.5, 1) != graph.erdos_renyi(20, 0.5, 2)


@given(st.integers(2, 60), st.integers(1, 5))
def test_a_ring_lattice_is_connected_with_bounded_degree(n: int, k: int) -> None:
    a = graph.adjacency(n, graph.ring_lattice(n, k))
    assert graph.is_connected(a)
    assert graph.degree(a).max() <= 2 * k


@st.composite
def point_sets(draw: st.DrawFn) -> np.ndarray:
    n = draw(st.integers(2, 40))
    coords = st.floats(-5, 5, allow_nan=False)
    pts = np.array([[draw(coords), draw(coords)] for _ in range(n)])
    # Distinct points: a formation never puts two robots on one spot.
    assume(len({(round(x, 6), round(y, 6)) for x, y in pts}) == n)
    return pts


@given(point_sets(), st.integers(1, 4))
def test_k_nearest_links_every_node_to_its_nearest_and_is_connected(
    pts: np.ndarray, k: int
) -> None:
    edges = graph.k_nearest(pts, k)
    a = graph.adjacency(len(pts), edges)
    assert graph.is_connected(a)
    assert graph.degree(a).min() >= min(k, len(pts) - 1)


def test_k_nearest_bridges_two_far_clusters_with_their_closest_pair() -> None:
    left = [[0.0, 0.0], [0.3, 0.0], [0.0, 0.3]]
    right = [[10.0, 0.0], [10.3, 0.0], [10.0, 0.3]]
    edges = graph.k_nearest(np.array(left + right), 2)
    crossing = [(i, j) for i, j in edges if (i < 3) != (j < 3)]
    assert crossing == [(1, 3)]


@given(point_sets())
def test_delaunay_is_connected_and_planar_sized(pts: np.ndarray) -> None:
    edges = graph.delaunay(pts)
    assert graph.is_connected(graph.adjacency(len(pts), edges))
    assert len(edges) <= max(1, 3 * len(pts) - 6)


def test_delaunay_of_collinear_points_is_a_chain_in_order_along_the_line() -> None:
    pts = np.array([[2.0, 2.0], [0.0, 0.0], [1.0, 1.0], [3.0, 3.0]])
    assert graph.delaunay(pts) == [(0, 2), (0, 3), (1, 2)]


def test_delaunay_of_a_square_grid_has_degree_at_most_eight() -> None:
    pts = np.array([[i, j] for i in range(10) for j in range(10)], dtype=float)
    a = graph.adjacency(100, graph.delaunay(pts))
    assert graph.is_connected(a) and graph.degree(a).max() <= 8
