"""The motion-capture bridge: OptiTrack NatNet 2.5 to 4.x into `pose/<robot>` on Zenoh.

Modules, pure first:

* `natnet`: the codec, bytes <-> frozen records for every NatNet message and bitstream
  version; one error type, `NatNetDecodeError`.
* `axes`: Motive's Y-up / Z-up rigid-body poses <-> floor poses (x, y, yaw).
* `stats`: frame-number gap detection, rates, latency percentiles.
* `session`: the client's protocol state without I/O (version, server info, drops).
* `dump`: records as JSON for `swarm mocap decode`; `pcap`: UDP payloads of captures.
* `client`: the asyncio UDP shell (multicast join or unicast with keep-alive).
* `bridge`: frames to `Pose` messages and status; `cli`: `swarm mocap`.

May import `swarm` only. See docs/natnet.md.
"""
