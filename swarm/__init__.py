"""The kernel every swarm process shares.

Owns the wire protocol (key expressions, message models, codec), the swarm file, SE(2)
geometry and differential-drive kinematics, graph algebra, the Zenoh adapter (`swarm.bus`)
with its in-memory twin, and the `swarm` CLI root.

May import: numpy, pydantic, msgpack, typer, and zenoh (only inside `swarm.bus`). It never
imports a component (agent, leader, mocap_bridge, tb3_driver, sim): the CLI root finds
their commands and the driver back ends through entry points.
"""
