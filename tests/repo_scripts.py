"""Load a repository script that is not in a package (deploy/, bench/) for its tests.

On the test path through `[tool.pytest.ini_options] pythonpath`, so every test directory
imports it the same way.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType


def load_script(path: Path, name: str) -> ModuleType:
    """A fresh module of `path`, registered as `name` (its dataclasses look it up there)."""
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module
