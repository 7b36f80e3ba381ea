"""Bus profiles as Zenoh configuration: the downsampling rules an agent asks for."""

from __future__ import annotations

import json

from swarm.bus import BusProfile, zenoh_config


def test_downsampled_keys_become_one_ingress_rule_each_and_zenoh_accepts_them() -> None:
    profile = BusProfile.local(7447)
    assert "downsampling" not in dict(profile.json5_items())
    thinned = BusProfile(
        connect=profile.connect, downsample=(("s/pose/b", 75.0), ("s/pose/c", 75.0))
    )
    items = dict(thinned.json5_items())
    (rule_set,) = json.loads(items["downsampling"])
    assert rule_set["flows"] == ["ingress"] and rule_set["messages"] == ["put"]
    assert rule_set["rules"] == [
        {"key_expr": "s/pose/b", "freq": 75.0},
        {"key_expr": "s/pose/c", "freq": 75.0},
    ]
    conf = zenoh_config(thinned)  # raises on a key or shape this Zenoh does not know
    assert json.loads(conf.get_json("downsampling"))[0]["rules"][1]["key_expr"] == "s/pose/c"
