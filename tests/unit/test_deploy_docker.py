"""deploy/Dockerfile and its build context, read as instructions (tests/docker/ builds it).

The image is installed from the project's wheelhouse only (no registry reached from inside
the build), in two stages from one base, the final one with no compiler or build tool and
an unprivileged user; the build context (deploy/) copies nothing but what the image needs.
"""

from __future__ import annotations

import re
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
        if not line or line.startswith("#"):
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


def test_two_stages_from_the_same_base_the_local_one_by_default() -> None:
    build, runtime = stages(DOCKERFILE.read_text())
    assert build[0] == ("FROM", "${BASE_IMAGE} AS build")
    assert runtime[0] == ("FROM", "${BASE_IMAGE} AS runtime")
    arg = next(a for w, a in instructions(DOCKERFILE.read_text()) if w == "ARG")
    assert arg == "BASE_IMAGE=swarm-base:bookworm"
    assert 'NAME="${1:-swarm-base:bookworm}"' in (ROOT / "deploy" / "base_image.sh").read_text()


def test_build_stage_installs_the_project_from_the_wheelhouse_only() -> None:
    build, _ = stages(DOCKERFILE.read_text())
    assert ("COPY", "wheelhouse /wheels") in build
    runs = " ".join(a for w, a in build if w == "RUN")
    assert re.search(r"pip install --no-index --find-links /wheels +\"swarm-formation", runs)
    assert "-e " not in runs  # a real install: nothing in the venv points back at a source


def test_final_stage_has_no_build_tools_and_runs_unprivileged() -> None:
    _, runtime = stages(DOCKERFILE.read_text())
    text = " ".join(f"{w} {a}" for w, a in runtime)
    assert not BUILD_TOOLS.search(text), BUILD_TOOLS.search(text)
    assert "apt-get" not in text and "pip install" not in text
    assert ("COPY", "--from=build /opt/swarm /opt/swarm") in runtime
    users = [a for w, a in runtime if w == "USER"]
    assert users and users[-1].split(":")[0] not in ("root", "0")
    assert ("ENTRYPOINT", '["swarm"]') in runtime
    assert ("STOPSIGNAL", "SIGTERM") in runtime
    assert ("WORKDIR", "/runs") in runtime
    assert not any(w == "VOLUME" for w, _ in runtime)  # no anonymous volume per container


def test_the_build_context_lets_in_only_what_is_copied() -> None:
    rules = [
        line
        for line in (ROOT / "deploy" / ".dockerignore").read_text().splitlines()
        if line and not line.startswith("#")
    ]
    assert rules[0] == "*"  # everything out (the TLS keys in zenoh/secure/ above all) ...
    allowed = {r.removeprefix("!") for r in rules[1:]}
    copied = {
        a.split()[0]
        for stage in stages(DOCKERFILE.read_text())
        for w, a in stage
        if w == "COPY" and not a.startswith("--from")
    }
    # ... and back in, exactly what the Dockerfile copies.
    assert {c.split("/")[0] for c in copied} == {a.split("/")[0] for a in allowed}
