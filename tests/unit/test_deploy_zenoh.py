"""deploy/zenoh: every config parses with Zenoh's own parser and says what its topology needs;
gen_acl.py writes one rule set and subject per member, which Zenoh accepts.

Parsing a config opens nothing: no session, no socket (the relaying itself is tested in
tests/integration/test_router_topologies.py).
"""

from __future__ import annotations

import json
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest
from repo_scripts import load_script

zenoh = pytest.importorskip("zenoh")

ZENOH = Path(__file__).resolve().parents[2] / "deploy" / "zenoh"
CONFIGS = sorted(p.name for p in ZENOH.glob("*.json5"))


def gen_acl() -> ModuleType:
    return load_script(ZENOH / "gen_acl.py", "gen_acl")


def get(conf: Any, key: str) -> Any:
    return json.loads(conf.get_json(key))


def load(name: str) -> Any:
    return zenoh.Config.from_file(str(ZENOH / name))


def test_the_topologies_are_all_there() -> None:
    assert set(CONFIGS) >= {
        "one-machine-router.json5",
        "lab-peer.json5",
        "lab-router.json5",
        "robot-client.json5",
        "room-a-router.json5",
        "room-b-router.json5",
        "compose-router.json5",
        "compose-client.json5",
    }


@pytest.mark.parametrize("name", CONFIGS)
def test_config_parses_with_a_short_lease_and_timestamps(name: str) -> None:
    conf = load(name)
    assert get(conf, "mode") in ("router", "peer", "client")
    assert get(conf, "transport/link/tx/lease") == 1000
    assert get(conf, "timestamping/enabled") is True


@pytest.mark.parametrize("name", [n for n in CONFIGS if n != "lab-peer.json5"])
def test_only_the_lan_peer_scouts_by_multicast(name: str) -> None:
    assert get(load(name), "scouting/multicast/enabled") is False


def test_lan_peer_scouts_on_one_named_interface() -> None:
    conf = load("lab-peer.json5")
    assert get(conf, "mode") == "peer"
    assert get(conf, "scouting/multicast/enabled") is True
    assert get(conf, "scouting/multicast/interface") == "wlan0"


def test_routers_listen_and_room_b_links_to_room_a() -> None:
    for name in CONFIGS:
        conf = load(name)
        if get(conf, "mode") == "router":
            assert get(conf, "listen/endpoints"), name
    assert get(load("one-machine-router.json5"), "listen/endpoints") == ["tcp/127.0.0.1:7447"]
    assert get(load("room-a-router.json5"), "connect/endpoints") == []
    assert get(load("room-b-router.json5"), "connect/endpoints") == ["tcp/room-a.local:7447"]
    assert get(load("robot-client.json5"), "connect/endpoints") == ["tcp/mocap-pc.local:7447"]


ROBOTS = ["tb3_1", "tb3_2", "tb3_3"]


def test_one_rule_set_and_subject_per_robot() -> None:
    g = gen_acl()
    acl = g.access_control("lab", g.members_for(ROBOTS))
    assert acl["default_permission"] == "deny" and acl["enabled"] is True
    rules = {r["id"]: r for r in acl["rules"]}
    subjects = {s["id"]: s for s in acl["subjects"]}
    for r in ROBOTS:
        assert rules[f"publish-{r}"]["key_exprs"] == [
            f"swarm/lab/state/{r}",
            f"swarm/lab/status/{r}",
            f"swarm/lab/cmd/{r}",
        ]
        assert rules[f"publish-{r}"]["flows"] == ["ingress"]
        assert rules[f"alive-{r}"]["key_exprs"] == [f"swarm/lab/alive/{r}"]
        assert subjects[f"cn-{r}"]["cert_common_names"] == [r]
    assert rules["publish-leader"]["key_exprs"] == [
        "swarm/lab/leader/**",
        "swarm/lab/status/leader",
    ]
    assert rules["publish-mocap"]["key_exprs"][: len(ROBOTS) + 1] == [
        *(f"swarm/lab/pose/{r}" for r in ROBOTS),
        "swarm/lab/poses/mocap",
    ]
    # Nobody but the leader writes leader/**; nobody but mocap writes poses.
    for rid, rule in rules.items():
        if rid.startswith("publish-") and rid not in ("publish-leader",):
            assert not any("/leader/" in k for k in rule["key_exprs"]), rid
        if rid.startswith("publish-") and rid != "publish-mocap":
            assert not any("/pose/" in k or "/poses/" in k for k in rule["key_exprs"]), rid
    assert "publish-observer" not in rules and "cn-observer" not in subjects
    # Only the operator puts goals, one key per robot, and it holds no liveliness token.
    assert rules["publish-operator"]["key_exprs"] == [f"swarm/lab/goal/{r}" for r in ROBOTS]
    assert "alive-operator" not in rules
    for rid, rule in rules.items():
        if rid.startswith("publish-") and rid != "publish-operator":
            assert not any("/goal/" in k for k in rule["key_exprs"]), rid
    assert "publish-world" not in rules
    assert "publish-world" in {
        r["id"] for r in g.access_control("lab", g.members_for(ROBOTS, True))["rules"]
    }
    for policy in acl["policies"]:
        assert set(policy["rules"]) <= set(rules) and set(policy["subjects"]) <= set(subjects)


def test_reserved_names_are_refused() -> None:
    g = gen_acl()
    with pytest.raises(ValueError, match="leader"):
        g.members_for(["tb3_1", "leader"])


def test_zenoh_accepts_the_generated_configs(tmp_path: Path) -> None:
    g = gen_acl()
    swarm = tmp_path / "swarm.toml"
    swarm.write_text(
        'name = "lab"\n'
        + "".join(f'[[robots]]\nname = "{r}"\n' for r in ROBOTS)
        + '[graph]\nedges = [["tb3_1", "tb3_2"], ["tb3_2", "tb3_3"]]\ninformed = ["tb3_1"]\n'
    )
    out = tmp_path / "secure"
    assert g.main(["--config", str(swarm), "--out", str(out), "--router-host", "pc.lab"]) == 0
    router = zenoh.Config.from_file(str(out / "router.json5"))
    assert get(router, "transport/link/protocols") == ["tls"]
    assert get(router, "transport/link/tls/enable_mtls") is True
    assert get(router, "access_control/enabled") is True
    # + all, leader, mocap, operator
    assert len(get(router, "access_control/subjects")) == len(ROBOTS) + 4
    client = zenoh.Config.from_file(str(out / "client-tb3_2.json5"))
    assert get(client, "connect/endpoints") == ["tls/pc.lab:7447"]
    assert get(client, "transport/link/tls/connect_certificate") == "/etc/swarm/tls/tb3_2.pem"
    assert get(client, "transport/link/tls/enable_mtls") is True
    assert sorted(p.name for p in out.iterdir()) == sorted(
        ["router.json5"]
        + [f"client-{m}.json5" for m in [*ROBOTS, "leader", "mocap", "operator", "observer"]]
    )
    bad = tmp_path / "bad.toml"
    bad.write_text("robots = 3\n")
    assert g.main(["--config", str(bad), "--out", str(out)]) == 2


def test_the_shipped_example_is_up_to_date(tmp_path: Path) -> None:
    g = gen_acl()
    swarm = ZENOH.parent / "compose" / "swarm.toml"
    assert g.main(["--config", str(swarm), "--out", str(tmp_path)]) == 0
    for f in tmp_path.iterdir():
        shipped = ZENOH / "secure" / f.name
        assert shipped.read_text() == f.read_text(), f"regenerate {shipped}"
