"""Settings for every suite."""

from __future__ import annotations

from hypothesis import settings

# Hypothesis's per-example deadline is a timing assertion: on a loaded two-core machine a
# first example that imports scipy or warms numpy can take a second. Verdicts must not depend
# on load, so examples have no deadline; speed is measured in bench/.
settings.register_profile("swarm", deadline=None, print_blob=True)
settings.load_profile("swarm")
