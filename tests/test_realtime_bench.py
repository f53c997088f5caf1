"""`biped bench realtime` in both link modes: a short run with one push, the JSON's shape and sanity."""

from __future__ import annotations

import argparse

import pytest

from bench import realtime

pytestmark = pytest.mark.integration

SERVICES = {"estimation", "analytic", "motion", "plant"}


@pytest.mark.parametrize("links", ["router", "peer"])
def test_realtime_bench_reports_sane_figures(links, monkeypatch, private_config):
    monkeypatch.delenv("BIPED_ZENOH_CREDENTIALS", raising=False)
    port = int(private_config("unused").endpoints[0].rsplit(":", 1)[1])  # a free port for the bench's router
    args = argparse.Namespace(duration=8.0, impulse=1.5, push_every=6.0, links=links, port=port, seed=0)
    r = realtime.run(args)
    assert r["links"] == links and r["mode"] == "analytic"
    assert r["ticks"] > 0 and 0 <= r["late_ticks"] <= r["ticks"]
    assert 0.0 <= r["late_fraction"] <= 1.0
    assert r["previewed_ticks"] == r["late_ticks"], r  # every late tick has the latest targets' preview to play
    assert 0.3 < r["rtf"] < 1.3, r  # paced by the wall clock, not free-running
    chain = r["chain_ms"]
    assert chain["n"] > 0 and 0.0 < chain["p50"] <= chain["p99"] <= chain["max"]
    assert "router" in r["chain_measured_at"]
    assert r["pushes"] == {"sent": 1, "applied": 1, "impulse": 1.5, "every_s": 6.0}
    assert isinstance(r["fell"], bool) and len(r["falls"]) == int(r["fell"])
    assert set(r["handlers"]) == SERVICES
    for h in r["handlers"].values():
        assert h is not None and 0.0 <= h["p50_ms"] <= h["p99_ms"] <= h["max_ms"]
    assert len(r["loadavg_start"]) == 3
    if links == "peer":  # every service linked directly to every other one: one hop per message
        assert set(r["peer_links"]) == SERVICES
        assert all(set(peers) == SERVICES - {name} for name, peers in r["peer_links"].items())
        assert r["direct_peer_links"] == 6
    else:
        assert r["peer_links"] == {} and r["direct_peer_links"] == 0
