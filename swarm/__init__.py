"""The kernel every swarm process shares.

Owns the wire protocol (key expressions, message models, codec), the swarm file, SE(2)
geometry and differential-drive kinematics, graph algebra, the Zenoh adapter (`swarm.bus`)
with its in-memory twin, the record of a machine check (`swarm.checks`), and the `swarm`
CLI root.

May import: numpy, pydantic, msgpack, typer, zenoh (only inside `swarm.bus`) and scipy
(only inside `swarm.graph.delaunay`, so an agent never loads it). It imports no component
and names none: the CLI root finds their commands through entry points. The roles and
keys of the protocol (an agent's state, the leader's reference) are the wire's vocabulary,
not packages. tests/unit/test_import_contract.py holds every package to what it may import.
"""
