"""The simulated robot through the real services: plant + motion processes over a real router."""

from __future__ import annotations

import dataclasses
import json
from concurrent.futures import ThreadPoolExecutor

import pytest

from orchestrator.params import resolve, to_builtins
from orchestrator.trial import PushSpec, run_trial

pytestmark = pytest.mark.integration


def test_open_loop_trial_walks_10s_without_falling(tmp_path, private_config):
    r = run_trial("open_loop", duration=10.0, seed=3, config=private_config("t1"), run_dir=tmp_path)
    assert not r["fell"], r
    assert r["sim_time"] >= 10.0 and r["steps"] >= 10  # stepping after the 5 s start-up, ~2.2 steps/s
    assert r["estimated_steps"] is None  # open loop runs no estimator: not "0 steps estimated"
    assert r["foot_clearance_m"] >= 0.02


def test_strong_push_produces_a_fall_event(tmp_path, private_config):
    r = run_trial("open_loop", duration=12.0, seed=1, pushes=[PushSpec(6.0, 7.0)], config=private_config("t2"),
                  run_dir=tmp_path)
    assert r["fell"] and r["fall_reason"] in ("tilt", "height")
    assert 7.0 < r["fall_time"] < 10.0


def test_lockstep_is_deterministic(tmp_path, private_config):
    """The three trials run at the same time, each stack on a router of its own: the two of seed 5 see
    different timings."""
    def trial(i: int, seed: int) -> dict:
        return run_trial("open_loop", duration=6.0, seed=seed, pushes=[PushSpec(1.0, 5.5)],
                         config=private_config(f"d{i}"), run_dir=tmp_path / str(i))

    with ThreadPoolExecutor(3) as pool:
        runs = [f.result() for f in [pool.submit(trial, i, seed) for i, seed in enumerate((5, 5, 6))]]
    assert runs[0]["trajectory_hash"] == runs[1]["trajectory_hash"]
    assert runs[0]["trajectory_hash"] != runs[2]["trajectory_hash"]


def test_realtime_mode_paces_the_plant_by_the_wall_clock(tmp_path, private_config):
    config = dataclasses.replace(private_config("rt1"), timing="realtime")
    r = run_trial("open_loop", duration=6.0, seed=2, config=config, run_dir=tmp_path, health=True)
    # paced, not free-running (lockstep runs ~4x real time here); the lower bound only guards against a plant
    # that hardly steps: a loaded 2-core machine has measured 0.64 (real-time figures: `biped bench sim`)
    assert not r["fell"] and 0.4 < r["loop_rtf"] < 1.3, r
    assert set(r["deadline_misses"]) == {"motion", "plant"}


def test_learning_in_lockstep_equals_the_in_process_stack(tmp_path, private_config):
    """learned_only from scratch, exploring (it disturbs its own steps), a push that fells the robot, then an
    episode with what it learned: the real services (update worker process, model files, async swap) give
    bit-identical trajectories to orchestrator.inproc, so lockstep learning runs do not depend on the
    machine's speed. The command comes several steps before the first Reset: what the robot steps until
    the Reset lands (a wall-clock time) teaches nothing (WalkCommand.from_episode)."""
    import zenoh

    from orchestrator.inproc import InProcessStack
    from orchestrator.link import RobotLink
    from orchestrator.stack import LocalStack, start_router, stop_pid_file
    from interfaces import StepEvent, mode_services
    from orchestrator.trial import record_trial, trajectory_hash

    episodes = [(1000, 7.5, [PushSpec(3.5, 6.2)]), (1001, 7.0, [])]
    config = private_config("lrn")
    start_router(config, tmp_path)
    params = resolve({"learner": {"explore": {"step": 0.04, "time": 0.03, "every": 3, "start": 6}}})
    stack = LocalStack(config, mode_services("learned_only"), tmp_path,
                       {"BIPED_SEED": "0", "BIPED_LEARNING_DIR": str(tmp_path / "models"),
                        "BIPED_PARAMS": json.dumps(to_builtins(params))})
    stack.start()
    session = zenoh.open(config.zenoh_config("client"))
    link = RobotLink(session, config.robot)
    try:
        link.command("learned_only", from_episode=1)
        stepped = 0
        while stepped < 4:  # steps of episode 0 under the learning command
            ev = link.next_event(20.0)
            assert ev is not None, "the stack sent nothing for 20 s"
            stepped += isinstance(ev, StepEvent) and ev.episode == 0
        served = [record_trial(link, "learned_only", (0.0, 0.0, 0.0), seed, duration, pushes, episode=i)
                  for i, (seed, duration, pushes) in enumerate(episodes, start=1)]
    finally:
        link.close()
        session.close()
        stack.stop()
        stop_pid_file(tmp_path / "router.pid")
    local = InProcessStack(mode="learned_only", params=params, learning=True)
    in_process = [local.episode(seed, duration, pushes) for seed, duration, pushes in episodes]
    assert served[0].fall is not None and in_process[0].fall is not None
    assert served[0].fall.tick - served[0].truth[0].tick == in_process[0].fall.tick - in_process[0].truth[0].tick
    assert local.learner.n_updates > 10  # it did learn, from the steps and from the fall
    assert local.learning_node.explored_steps > 3
    for a, b in zip(served, in_process):
        assert trajectory_hash(a.truth) == trajectory_hash(b.truth)
