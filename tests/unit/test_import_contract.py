"""The import contract: which package may import which, and which modules stay pure.

The rules are a table of what each top-level package MAY import of the project (anything
else of the project is refused), and a list of pure modules that may not reach zenoh or
asyncio, directly or through any project module they import. grimp (the import graph
behind import-linter) parses the sources; the rules are checked here rather than as
import-linter contracts because those only forbid: a new package would have to be added to
every other contract's forbidden list, and forgetting one passes in silence. Here a
package missing from the table fails, and "observe may import sim's pure modules" is one
line, not a list of sim's other modules.

To add a package: one line in MAY_IMPORT (and in PURE if it is pure), and `pkg*` in
pyproject's setuptools include, which this test compares with the table.
"""

from __future__ import annotations

import copy
import tomllib
from collections.abc import Iterable
from functools import cache
from pathlib import Path

import grimp
import pytest

ROOT = Path(__file__).resolve().parents[2]

# What each package may import of the project: a package or a module, with its submodules.
# A package always may import itself.
MAY_IMPORT: dict[str, tuple[str, ...]] = {
    "swarm": (),  # the kernel: no component
    # the Driver interface and its factory lookup; the planners for `swarm goto`
    "agent": ("swarm", "tb3_driver", "nav"),
    "leader": ("swarm", "nav"),  # formations that navigate: the frame's path through the map
    "mocap_bridge": ("swarm",),  # a decoder: never the agent, the leader or the sim
    "tb3_driver": ("swarm",),  # the drivers: likewise
    # its NatNet encoder; agent and leader run as processes (but see MODULE_MAY_IMPORT),
    # except the agent's pure tracker, which `swarm bench navigation` drives a robot with
    "sim": ("swarm", "nav", "mocap_bridge", "agent.tracking"),
    "doctor": ("swarm",),  # back ends' checks come through entry points
    "nav": ("swarm",),
    # recording, replay, plots and the live view: the sim's pure trace and figure code
    "observe": (
        "swarm",
        "sim.metrics",
        "sim.rundir",
        "sim.record",
        "sim.errors",
        "sim.report",
    ),  # maps and planners, for the sim's obstacles and the agents' paths
}

# A module that may import more than the rest of its package: the in-process engine runs
# the agent, the leader and the sim driver in the sim's own process, and is imported only
# when `swarm sim --engine inproc` asks for it; every other sim module still may not.
MODULE_MAY_IMPORT: dict[str, tuple[str, ...]] = {
    # the in-process engine runs the same agent, leader and recorder as the processes do
    "sim.inproc": ("agent", "leader", "tb3_driver.sim", "observe.record"),
}

# Pure modules (with their submodules): no zenoh, no asyncio, even through what they import.
PURE: tuple[str, ...] = (
    "agent.consensus",
    "agent.formation",
    "agent.tracking",
    "agent.safety",
    "agent.obstacles",
    "agent.estimator",
    "agent.deadlock",
    "agent.navigate",
    "leader.reference",
    "leader.shapes",
    "leader.motions",
    "leader.feasibility",
    "leader.gather",
    "leader.pace",
    "leader.avoid",
    "leader.navigate",
    "mocap_bridge.natnet",
    "mocap_bridge.session",
    "mocap_bridge.stats",
    "mocap_bridge.axes",
    "sim.plant",
    "sim.metrics",
    "sim.report",
    "sim.obstacles",
    "nav",
    "sim.options",
    "leader.formation_file",
    "swarm.geometry",
    "swarm.graph",
    "swarm.protocol",
    "swarm.config",
    "swarm.checks",
    "doctor.checks",
    "tb3_driver.opencr",
)
IMPURE = ("zenoh", "asyncio")


def within(module: str, prefixes: Iterable[str]) -> bool:
    return any(module == p or module.startswith(f"{p}.") for p in prefixes)


@cache
def project_graph() -> grimp.ImportGraph:
    return grimp.build_graph(
        *MAY_IMPORT,
        include_external_packages=True,
        exclude_type_checking_imports=True,
        cache_dir=None,
    )


def where(graph: grimp.ImportGraph, importer: str, imported: str) -> str:
    details = graph.get_import_details(importer=importer, imported=imported)
    if not details:
        return ""
    first = details[0]
    return f" (line {first['line_number']}: {first['line_contents']})"


def layer_violations(graph: grimp.ImportGraph) -> list[str]:
    found = []
    for importer in sorted(graph.modules):
        package = importer.split(".")[0]
        if package not in MAY_IMPORT:
            continue
        allowed = (package, *MAY_IMPORT[package], *MODULE_MAY_IMPORT.get(importer, ()))
        for imported in sorted(graph.find_modules_directly_imported_by(importer)):
            target = imported.split(".")[0]
            if target in MAY_IMPORT and not within(imported, allowed):
                may = ", ".join(MAY_IMPORT[package]) or "nothing of the project"
                found.append(
                    f"{importer} imports {imported}{where(graph, importer, imported)}; "
                    f"{package} may import: {may}"
                )
    return found


def purity_violations(graph: grimp.ImportGraph) -> list[str]:
    found = []
    for module in sorted(m for m in graph.modules if within(m, PURE)):
        for bad in IMPURE:
            if bad not in graph.modules:
                continue
            chain = graph.find_shortest_chain(importer=module, imported=bad)
            if chain:
                found.append(f"{module} is pure but reaches {bad}: {' -> '.join(chain)}")
    return found


def test_the_packages_keep_to_what_they_may_import() -> None:
    assert layer_violations(project_graph()) == []


def test_pure_modules_reach_neither_zenoh_nor_asyncio() -> None:
    graph = project_graph()
    missing = [p for p in PURE if p not in graph.modules]
    assert missing == [], f"listed as pure but not found: {missing}"
    assert purity_violations(graph) == []


def test_every_installed_package_is_in_the_table() -> None:
    """A new top-level package must say what it may import before it ships."""
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    include = pyproject["tool"]["setuptools"]["packages"]["find"]["include"]
    assert sorted(p.rstrip("*") for p in include) == sorted(MAY_IMPORT)
    assert sorted(pyproject["tool"]["mypy"]["packages"]) == sorted(MAY_IMPORT)


# --- the contract fails when it should -----------------------------------------------------


@pytest.mark.parametrize(
    ("importer", "imported", "expect"),
    [
        ("swarm.protocol", "agent.runtime", "swarm.protocol imports agent.runtime"),
        ("swarm.cli", "doctor.cli", "swarm may import: nothing of the project"),
        ("tb3_driver.serial", "agent.tracking", "tb3_driver may import: swarm"),
        ("mocap_bridge.bridge", "leader.reference", "mocap_bridge may import: swarm"),
        ("tb3_driver.base", "sim.world", "tb3_driver.base imports sim.world"),
        ("sim.world", "agent.runtime", "sim may import: swarm, nav, mocap_bridge, agent.tracking"),
        (
            "sim.orchestrator",
            "leader.runtime",
            "sim may import: swarm, nav, mocap_bridge, agent.tracking",
        ),
        ("sim.inproc", "tb3_driver.serial", "sim.inproc imports tb3_driver.serial"),
    ],
)
def test_a_forbidden_import_is_named(importer: str, imported: str, expect: str) -> None:
    graph = copy.deepcopy(project_graph())
    graph.add_import(importer=importer, imported=imported)
    found = layer_violations(graph)
    assert len(found) == 1 and expect in found[0], found


@pytest.mark.parametrize(
    ("importer", "imported", "expect"),
    [
        ("leader.shapes", "asyncio", "leader.shapes is pure but reaches asyncio"),
        ("mocap_bridge.natnet", "zenoh", "mocap_bridge.natnet is pure but reaches zenoh"),
        # Through another module: the kernel's geometry made impure taints its users.
        ("swarm.geometry", "swarm.bus", "agent.consensus is pure but reaches zenoh"),
    ],
)
def test_an_impure_import_is_named(importer: str, imported: str, expect: str) -> None:
    graph = copy.deepcopy(project_graph())
    graph.add_import(importer=importer, imported=imported)
    found = purity_violations(graph)
    assert any(expect in line for line in found), found
