"""`swarm doctor`: check one machine before a run, and say how to fix what is wrong.

Modules: `checks` (the pure decisions: facts in, `swarm.checks.Check` records out),
`machine` (gathers the facts of this machine and runs the checks in order), `tls` (the
facts of a TLS bus config: its files, certificate and a handshake), `cli` (the command).
The checks of a driver back end (a serial port, a DDS interface) are not here: each back
end contributes its own through the `swarm.doctor` entry-point group, by the name of its
driver.

May import: `swarm`. Never a component by name: back ends are found through entry points.
"""
