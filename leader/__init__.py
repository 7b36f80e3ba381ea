"""The virtual leader: formation shapes, trajectories of xi_d(t), feasibility, and its publisher.

Owns the pure reference model (shapes, motions, retiming: no I/O) and the thin runtime that
publishes xi_d and its derivatives on `swarm/<s>/leader/state` and the template on
`swarm/<s>/leader/formation`. The report's seven formations ship as data files in
`leader/formations/`.

May import: `swarm`.
"""
