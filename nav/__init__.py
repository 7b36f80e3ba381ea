"""Maps and planners for navigation among obstacles.

Owns the obstacle map built from the swarm file's `[arena]` (exact clearance to circles,
polygons and the walls, and the inflated occupancy grid), the quintic polynomial and the
retiming of any path within the wheel limits, A* with line-of-sight shortening and fillet
smoothing, the potential field with its stuck report, and the visibility-graph shortest path
used as an independent reference.

Pure: no I/O, no zenoh, no asyncio. May import numpy, scipy and swarm's pure modules
(`swarm.config` for the arena model, `swarm.geometry`).
"""
