"""The virtual leader: formation shapes, trajectories of xi_d(t), feasibility, and its publisher.

Owns the pure reference model (shapes, motions, retiming, the gathering gate and slot
assignment: no I/O) and the thin runtime that publishes xi_d and its derivatives on
`swarm/<s>/leader/state` and the template on `swarm/<s>/leader/formation` (reading
the pose frames `poses/*` only to gather and pace). The report's seven formations ship as
data files in `leader/formations/`.

May import: `swarm`, and `nav` for a path segment planned through the swarm file's map
(`leader.navigate`: the formation's footprint, shrinking through narrow passages).
"""
