"""The message bus seam: the only place in the project that imports zenoh.

`open_bus(profile)` gives a `ZenohBus`; `MemoryBus` is an in-process twin with the same
interface for unit tests. Handlers always run on the asyncio loop that opened the bus,
never on a Zenoh thread, so components need no locks.
"""

from swarm.bus._base import (
    Bus,
    Handler,
    LivelinessHandler,
    Subscription,
    Token,
    bus_counters,
    key_matches,
)
from swarm.bus._faults import FaultyBus
from swarm.bus._memory import MemoryBus, MemoryHub
from swarm.bus._profiles import BusProfile
from swarm.bus._zenoh import ZenohBus, open_bus, run_router, zenoh_config

__all__ = [
    "Bus",
    "BusProfile",
    "FaultyBus",
    "Handler",
    "LivelinessHandler",
    "MemoryBus",
    "MemoryHub",
    "Subscription",
    "Token",
    "ZenohBus",
    "bus_counters",
    "key_matches",
    "open_bus",
    "run_router",
    "zenoh_config",
]
