"""The per-robot controller: one `swarm agent` process per robot, no master.

Pure layers (numpy only, no I/O, no asyncio, no Zenoh): `consensus` (the formation-state
estimator, report eqs. 3.35/3.36), `formation` (targets, eq. 3.37 with a scale), `tracking`
(move-to-pose eq. 3.9 and a feed-forward trajectory tracker, wheel saturation, acceleration
limits), `navigate` (a `swarm goto` goal: planning with `nav` and the target along the
plan). `runtime` wires them to the bus and a driver at a fixed rate, its message handlers in
`inputs`; `cli` holds the `agent` and `goto` commands (`goto` follows a goal through the
agent's status).

May import: `swarm`, `tb3_driver` for its `Driver` interface and factory lookup, and `nav`
(only once a goal arrives, so a plain agent loads no planner).
"""
