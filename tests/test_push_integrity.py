"""A push is stored as measured only when the plant acknowledged exactly the planned push (PushApplied)."""

from __future__ import annotations

import msgspec

from interfaces import PushApplied
from orchestrator import campaign as cf
from orchestrator.inproc import InProcessBackend
from orchestrator.protocol import ack_problem, blocks, run_block
from orchestrator.results import ResultStore

#: the tiny campaign of conftest, shorter: three 0.5 N s pushes soon after the start
CAMPAIGN = {"name": "acks", "seed": 5, "walk": {"startup": 2.0},
            "push": {"count": 3, "impulse": {"values": [0.5]}, "window": 1.0, "settle": 1.5, "jitter": 0.3}}


def campaign(tiny_campaign) -> cf.Campaign:
    return cf.load(tiny_campaign(**CAMPAIGN))[0]


def test_ack_problem_names_what_differs(tiny_campaign):
    c = campaign(tiny_campaign)
    planned = cf.plan(c)[0]
    ack = PushApplied(tick=500, t=5.0, push_id=planned.index, impulse=planned.impulse, direction=[1.0, 0.0],
                      duration=c.push.duration)
    assert ack_problem(c, planned, 500, [ack]) is None
    assert "did not acknowledge" in ack_problem(c, planned, 500, [])
    assert "2 times" in ack_problem(c, planned, 500, [ack, ack])
    for change in ({"tick": 501}, {"impulse": planned.impulse + 0.1}, {"direction": [0.0, 1.0]}, {"duration": 0.2}):
        assert "planned" in ack_problem(c, planned, 500, [msgspec.structs.replace(ack, **change)]), change
    other = msgspec.structs.replace(ack, push_id=planned.index + 1)
    assert "did not acknowledge" in ack_problem(c, planned, 500, [other])


class LosingBackend(InProcessBackend):
    """The real in-process stack, but the second push never reaches the plant (as a push lost on the way)."""

    def push(self, push_id, at_tick, impulse, direction, duration):
        if push_id != 1:
            super().push(push_id, at_tick, impulse, direction, duration)


def test_a_push_that_never_reached_the_plant_is_stored_invalid_with_the_reason(tmp_path, tiny_campaign):
    c = campaign(tiny_campaign)
    store = ResultStore(tmp_path / "out")
    for block in blocks(cf.plan(c), 1):
        run_block(c, block, LosingBackend(c), store)
    rows = store._db.execute("SELECT push_index, valid, invalid_reason FROM pushes ORDER BY push_index").fetchall()
    store.close()
    assert [r[:2] for r in rows] == [(0, 1), (1, 0), (2, 1)]
    assert "did not acknowledge" in rows[1][2] and rows[0][2] is None
