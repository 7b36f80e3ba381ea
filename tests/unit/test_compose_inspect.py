"""deploy/compose.py reads Docker's state through a `docker` on PATH: here, a scripted one.

The recorder container runs with --rm, so it can go between `docker ps` listing it and
`docker inspect` reading it; a real CI run failed that way. These pin what happens then.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from types import ModuleType

import pytest
from repo_scripts import load_script

DEPLOY = Path(__file__).resolve().parents[2] / "deploy"


def load_compose() -> ModuleType:
    return load_script(DEPLOY / "compose.py", "deploy_compose_tool")


compose = load_compose()


def fake_docker(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, gone: str, other: str) -> None:
    """A `docker` that lists containers a, b and c; `gone` no longer exists, `other` errs."""
    record = {
        cid: {
            "Id": cid,
            "Config": {"Labels": {compose.SERVICE_LABEL: f"svc-{cid}"}},
            "Mounts": [
                {"Type": "volume", "Name": f"vol-{cid}"},
                {"Type": "bind", "Source": "/runs"},
            ],
        }
        for cid in "abc"
    }
    script = tmp_path / "docker"
    script.write_text(
        f"""#!{sys.executable}
import json, sys
records = {json.dumps(record)!r}
records = json.loads(records)
args = sys.argv[1:]
if args[0] == "ps":
    print("a\\nb\\nc")
    sys.exit(0)
assert args[0] == "inspect"
found, failed = [], 0
for cid in args[1:]:
    if cid == {gone!r}:
        print("Error: No such object: " + cid, file=sys.stderr)
        failed = 1
    elif cid == {other!r}:
        print("Cannot connect to the Docker daemon", file=sys.stderr)
        failed = 1
    else:
        found.append(records[cid])
print(json.dumps(found))
sys.exit(failed)
"""
    )
    script.chmod(0o755)
    monkeypatch.setenv("PATH", f"{tmp_path}:/usr/bin:/bin")


def test_a_container_that_vanished_before_it_was_inspected_is_left_out(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    fake_docker(tmp_path, monkeypatch, gone="b", other="")
    monkeypatch.setenv("SWARM_COMPOSE", "docker compose")
    swarm = compose.Swarm("p")
    assert sorted(swarm.containers()) == ["svc-a", "svc-c"]
    assert swarm.mounted_volumes() == {"vol-a", "vol-c"}


def test_every_container_is_read_when_none_vanished(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    fake_docker(tmp_path, monkeypatch, gone="", other="")
    assert [c["Id"] for c in compose.inspect_present(["a", "b", "c"])] == ["a", "b", "c"]
    assert compose.inspect_present([]) == []


def test_any_other_inspect_failure_is_an_error_that_says_so(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    fake_docker(tmp_path, monkeypatch, gone="a", other="c")
    with pytest.raises(compose.ComposeError, match=r"docker inspect c .*Cannot connect"):
        compose.inspect_present(["a", "b", "c"])
