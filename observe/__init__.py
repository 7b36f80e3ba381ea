"""Seeing the swarm: MCAP recording, replay, plots from any run, and the live view.

Owns `swarm record` (MCAP, or a run folder through sim.record), `swarm replay`, `swarm plot`
and `swarm view` (browser page and Foxglove WebSocket). It may import the kernel `swarm` and
sim's pure modules (sim.metrics, sim.rundir's figure writers, and sim.record for the run-folder
form of `swarm record`); it never imports agent, leader, tb3_driver or mocap_bridge, and it
never commands a robot: the live view and the recorder only subscribe.
"""
