"""deploy/Dockerfile, read as instructions (no Docker engine here to build it).

The image must come from the project's own pyproject (every package it declares copied
into the build stage and installed from there), in two stages, the final one with no
compiler or build tool and an unprivileged user.
"""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
DOCKERFILE = ROOT / "deploy" / "Dockerfile"
BUILD_TOOLS = re.compile(r"\b(gcc|g\+\+|build-essential|make|cmake|clang|python3-dev)\b")


def instructions(text: str) -> list[tuple[str, str]]:
    """(INSTRUCTION, arguments), continuation lines joined, comments dropped."""
    out: list[tuple[str, str]] = []
    pending = ""
    for raw in text.splitlines():
        line = raw.strip()
        if not pending and (not line or line.startswith("#")):
            continue
        if line.endswith("\\"):
            pending += line[:-1] + " "
            continue
        line = pending + line
        pending = ""
        word, _, rest = line.partition(" ")
        out.append((word.upper(), rest.strip()))
    return out


def stages(text: str) -> list[list[tuple[str, str]]]:
    result: list[list[tuple[str, str]]] = []
    for ins in instructions(text):
        if ins[0] == "FROM":
            result.append([])
        if result:
            result[-1].append(ins)
    return result


def test_two_stages_from_the_same_python_base() -> None:
    build, runtime = stages(DOCKERFILE.read_text())
    assert build[0] == ("FROM", "${PYTHON_IMAGE} AS build")
    assert runtime[0] == ("FROM", "${PYTHON_IMAGE} AS runtime")
    arg = next(a for w, a in instructions(DOCKERFILE.read_text()) if w == "ARG")
    assert re.fullmatch(r"PYTHON_IMAGE=python:3\.1[1-9]-slim-\w+", arg)


def test_build_stage_installs_the_project_from_its_own_pyproject() -> None:
    build, _ = stages(DOCKERFILE.read_text())
    copied = {a.split()[0] for w, a in build if w == "COPY"}
    copied |= {name for w, a in build if w == "COPY" for name in a.split()[:-1]}
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    packages = [p.rstrip("*") for p in project["tool"]["setuptools"]["packages"]["find"]["include"]]
    assert "pyproject.toml" in copied and project["project"]["readme"] in copied
    for pkg in packages:
        assert pkg in copied, f"the build stage does not copy the {pkg}/ package"
        assert (ROOT / pkg).is_dir()
    runs = " ".join(a for w, a in build if w == "RUN")
    assert re.search(r"pip install \"/src", runs)
    assert "-e " not in runs  # a real install: nothing in the venv points back at /src


def test_final_stage_has_no_build_tools_and_runs_unprivileged() -> None:
    _, runtime = stages(DOCKERFILE.read_text())
    text = " ".join(f"{w} {a}" for w, a in runtime)
    assert not BUILD_TOOLS.search(text), BUILD_TOOLS.search(text)
    assert "apt-get" not in text
    assert ("COPY", "--from=build /opt/swarm /opt/swarm") in runtime
    users = [a for w, a in runtime if w == "USER"]
    assert users and users[-1].split(":")[0] not in ("root", "0")
    assert ("ENTRYPOINT", '["swarm"]') in runtime
    assert ("STOPSIGNAL", "SIGTERM") in runtime
    assert any(w == "VOLUME" and "/runs" in a for w, a in runtime)


def test_the_dockerignore_keeps_the_venv_and_the_tests_out() -> None:
    ignored = (ROOT / "deploy" / "Dockerfile.dockerignore").read_text().split()
    assert {".venv", ".git", "tests", "runs"} <= set(ignored)
    assert "README.md" not in ignored  # pyproject's readme is part of the build
