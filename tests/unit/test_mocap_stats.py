"""Frame-number gap detection, percentiles and rates."""

from __future__ import annotations

import pytest

from mocap_bridge.stats import FrameSequence, Order, RateMeter, StreamStats, Window


def test_sequence_in_order_gaps_duplicates_late_and_resets() -> None:
    seq = FrameSequence(reset_after=100)
    assert seq.observe(10) is Order.FIRST
    assert seq.observe(11) is Order.NEXT
    assert seq.observe(15) is Order.GAP
    assert (seq.gaps, seq.lost) == (1, 3)
    assert seq.observe(15) is Order.DUPLICATE
    assert seq.observe(13) is Order.LATE
    assert seq.last == 15  # a late frame does not move the sequence back
    assert seq.observe(16) is Order.NEXT
    assert seq.observe(5) is Order.LATE  # 11 back, within reset_after
    assert seq.late == 2
    assert seq.observe(100_000) is Order.RESET
    assert seq.observe(100_001) is Order.NEXT
    assert seq.observe(3) is Order.RESET  # a take looped back to its start
    assert seq.resets == 2
    assert not Order.DUPLICATE.accepted and not Order.LATE.accepted
    assert Order.GAP.accepted and Order.RESET.accepted


def test_window_percentiles_nearest_rank_and_bounded() -> None:
    w = Window(size=100)
    assert w.percentile(50) is None
    for i in range(1, 201):
        w.add(float(i))
    w.add(float("nan"))  # ignored
    assert len(w.samples) == 100  # only the last 100: 101..200
    assert w.percentile(50) == 150.0
    assert w.percentile(99) == 199.0
    assert w.percentile(100) == 200.0


def test_rate_meter() -> None:
    r = RateMeter()
    assert r.rate(10.0) == 0.0
    r.tick(120)
    assert r.rate(11.0) == pytest.approx(120.0)
    r.tick(60)
    assert r.rate(11.5) == pytest.approx(120.0)


def test_stream_fields_report_latency_only_with_samples() -> None:
    s = StreamStats()
    fields = s.fields(1.0)
    assert "latency_p50_ms" not in fields and fields["latency_samples"] == 0
    for ms in (1.0, 2.0, 3.0, 10.0):
        s.latency_s.add(ms / 1000)
    fields = s.fields(2.0)
    assert fields["latency_p50_ms"] == 2.0 and fields["latency_p99_ms"] == 10.0
