"""The simulated world and the `swarm sim` orchestrator.

Owns the robot plants (unicycles with the Burger's wheel limits), the pose publisher (direct
poses, or real NatNet over UDP through the mocap bridge), ground truth, the run folder
(metrics.json, trace.csv, figures) and the process orchestration of a whole simulated swarm.

Modules, pure first: `plant`, `faults`, `metrics`, `report` (fault figures, summary text),
`options` (what a run is asked to do); `world` (the world process), `natnet_mocap`;
`rundir` (writes the run folder, `write_figures` included); `recorder` (what is collected
from the bus), `processes` (children), `waiting`, `errors`; `orchestrator` (`run_sim`, the
steps of `swarm sim`), `inproc` (its in-process engine), `record` (`swarm record`),
`bench`, `navbench` (`swarm bench navigation`), `cli`.

May import: `swarm`, `nav` (the arena's obstacles: contacts and clearance), and
`mocap_bridge` for its NatNet encoder. Never the agent or the leader:
the world talks to them over the bus, as real robots would, and `swarm sim` runs them as
processes. Two exceptions: `navbench` drives its robot in-process with the agent's pure
tracker (`agent.tracking`), the same code the agent runs, so its tracking errors are the
agent's; and `inproc` (`swarm sim --engine inproc`) runs the same agent, leader and world in
one process on a simulated clock; it is imported only when that engine is chosen.
"""
