"""The one error of the run shell (`swarm sim`, `swarm record`): which process, and why."""

from __future__ import annotations


class SimError(RuntimeError):
    """A run that could not start or finish; the message says which process and why."""
