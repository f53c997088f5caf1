"""The lockstep / realtime tick join as a pure state machine."""

from __future__ import annotations

import pytest

from services.runtime.tickjoin import MAX_AHEAD, TickJoin


def test_lockstep_waits_for_all_inputs_of_a_tick():
    j = TickJoin(("sensors", "plan"), trigger="sensors")
    assert j.offer("sensors", 0, "s0") == []
    ready = j.offer("plan", 0, "p0")
    assert [(r.tick, r.inputs) for r in ready] == [(0, {"sensors": "s0", "plan": "p0"})]


def test_lockstep_out_of_order_arrival_and_stale_ticks():
    j = TickJoin(("a", "b"), trigger="a")
    j.offer("b", 1, "b1")
    j.offer("a", 0, "a0")
    ready = j.offer("a", 1, "a1")
    assert [r.tick for r in ready] == [1]
    assert j.dropped == 1  # tick 0 can never complete any more
    assert j.offer("b", 0, "b0") == []  # late message of an old tick is ignored


def test_lockstep_replay_of_last_tick():
    j = TickJoin(("a",), trigger="a")
    j.offer("a", 5, "x")
    (ready,) = j.offer("a", 5, "x")
    assert ready.replay and ready.tick == 5


def test_required_subset_and_optional_inputs():
    j = TickJoin(("sensors", "plan", "offsets"), trigger="sensors", required=frozenset({"sensors"}))
    j.offer("plan", 3, "p3")
    (ready,) = j.offer("sensors", 3, "s3")
    assert ready.inputs == {"sensors": "s3", "plan": "p3"}
    j.set_required(["plan"])
    assert j.required == {"sensors", "plan"}
    with pytest.raises(ValueError):
        j.set_required(["nope"])


def test_clock_restart_resets_the_join():
    j = TickJoin(("a",), trigger="a")
    j.offer("a", 1000, "x")
    (ready,) = j.offer("a", 3, "y")  # a new plant counts from 0 again, even one that died young
    assert not ready.replay and ready.tick == 3


def test_a_tick_from_the_future_is_refused_in_lockstep():
    j = TickJoin(("sensors",), trigger="sensors")
    j.offer("sensors", 100, "s")
    assert j.accepts(100 + MAX_AHEAD, now=0.0)
    assert not j.accepts(100 + MAX_AHEAD + 1, now=1e6)  # lockstep: however long it waited
    assert TickJoin(("sensors",), trigger="sensors").accepts(10**9, now=0.0)  # a join that never ran takes any


def test_a_forged_first_tick_heals_at_the_next_real_one():
    j = TickJoin(("sensors",), trigger="sensors")
    j.offer("sensors", 10_050, "forged")
    (ready,) = j.offer("sensors", 10_000, "real")  # behind the forged one: the clock restarts on it
    assert ready.inputs == {"sensors": "real"}
    assert [r.tick for r in j.offer("sensors", 10_001, "real")] == [10_001]


def test_realtime_window_grows_with_the_wall_time_since_the_last_tick():
    j = TickJoin(("sensors",), trigger="sensors", timing="realtime")
    j.offer("sensors", 100, "s", now=50.0)
    assert not j.accepts(100 + MAX_AHEAD + 50, now=50.1)  # 0.1 s allows 20 ticks more, not 50
    assert j.accepts(100 + MAX_AHEAD + 50, now=50.3)  # a service paused 0.3 s sees the plant 30 ticks on


def test_pending_buffer_is_bounded():
    j = TickJoin(("a", "b"), trigger="a", max_pending=8)
    for k in range(100):
        j.offer("a", k, k)
    assert len(j._pending) <= 9 and j.dropped >= 91


def test_realtime_runs_on_trigger_and_counts_late_inputs():
    j = TickJoin(("sensors", "plan"), trigger="sensors", timing="realtime")
    assert j.offer("sensors", 0, "s0") == [] and j.dropped == 1  # plan never seen yet
    j.offer("plan", 0, "p0")
    (r1,) = j.offer("sensors", 1, "s1")
    assert r1.inputs == {"sensors": "s1", "plan": "p0"} and j.late == 1
    j.offer("plan", 2, "p2")
    (r2,) = j.offer("sensors", 2, "s2")
    assert r2.inputs["plan"] == "p2" and j.late == 1


def test_trigger_must_be_an_input():
    with pytest.raises(ValueError):
        TickJoin(("a",), trigger="b")
