"""Drives a robot: the `Driver` interface and its back ends.

Back ends: `sim` (commands to the simulated world over the bus), `serial` (a TurtleBot3's
OpenCR over Dynamixel Protocol 2.0), `dds` (a ROS 2 robot over Cyclone DDS), `zenoh-ros2`
(a ROS 2 robot over zenoh-bridge-ros2dds or rmw_zenoh). Every back end is wrapped in a
`Watchdog` that commands zero when the agent goes quiet.

May import: `swarm`. Knows nothing of the agent, the leader or the sim world's internals.
"""

from tb3_driver.base import Driver, DriverError, DriverFactory, Telemetry, Watchdog, load_driver

__all__ = ["Driver", "DriverError", "DriverFactory", "Telemetry", "Watchdog", "load_driver"]
