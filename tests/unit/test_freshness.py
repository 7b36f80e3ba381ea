"""Replay and rollback refusal per source: epochs, sequence numbers, forged jumps."""

from __future__ import annotations

from swarm.freshness import FUTURE_EPOCH, REPLAY, SEQ_JUMP, Freshness, FreshnessRules

NOW_NS = 1_800_000_000 * 10**9
RULES = FreshnessRules(stale_s=0.5, clock_skew_s=60.0, max_rate_hz=500.0)
E1 = NOW_NS - 100 * 10**9  # a session started 100 s ago
E2 = NOW_NS - 1 * 10**9  # the same source, restarted 1 s ago


def test_a_replay_is_refused_after_any_silence() -> None:
    f = Freshness(RULES)
    assert f.check("leader", E1, 10, 0.0, NOW_NS) is None
    assert f.check("leader", E1, 11, 0.02, NOW_NS) is None
    # Hours later (the old rule forgot after 0.5 s), the old message is still old.
    assert f.check("leader", E1, 5, 3600.0, NOW_NS) == REPLAY
    assert f.check("leader", E1, 11, 3600.0, NOW_NS) == REPLAY


def test_a_restarted_source_is_taken_at_once_and_its_old_session_never_again() -> None:
    f = Freshness(RULES)
    assert f.check("leader", E1, 5000, 0.0, NOW_NS) is None
    assert f.check("leader", E2, 1, 0.05, NOW_NS) is None  # restart: seq 1, new epoch
    assert f.check("leader", E2, 2, 0.07, NOW_NS) is None
    assert f.check("leader", E1, 4999, 10.0, NOW_NS) == REPLAY  # replayed after silence


def test_a_forged_huge_seq_or_future_epoch_cannot_lock_the_source_out() -> None:
    f = Freshness(RULES)
    assert f.check("leader", E1, 10, 0.0, NOW_NS) is None
    assert f.check("leader", E1, 2**62, 0.01, NOW_NS) == SEQ_JUMP
    assert f.check("leader", E1, 11, 0.02, NOW_NS) is None
    assert f.check("leader", NOW_NS + 3600 * 10**9, 1, 0.03, NOW_NS) == FUTURE_EPOCH
    assert f.check("leader", E1, 12, 0.04, NOW_NS) is None
    # A plausible forged epoch (just now) once: the genuine one is taken back once it is
    # silent, as the genuine session carries on.
    assert f.check("leader", NOW_NS, 1, 0.05, NOW_NS) is None
    assert f.check("leader", E1, 13, 0.3, NOW_NS) == REPLAY
    assert f.check("leader", E1, 14, 0.6, NOW_NS) is None
    assert f.check("leader", E1, 15, 0.62, NOW_NS) is None


def test_sources_are_independent() -> None:
    f = Freshness(RULES)
    assert f.check("tb3_2", E1, 3, 0.0, NOW_NS) is None
    assert f.check("tb3_4", E1, 1, 0.0, NOW_NS) is None
