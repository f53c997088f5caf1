"""Learning control: the gradient's signs and units, the learner, its saved models, the service process."""

from __future__ import annotations


import numpy as np
import pytest

from model import pendulum_cart
from plant.fmu.reference import simulate
from services.learning import gradient as G
from services.learning.learner import LearnerParams, WalkLearner, features, query
from services.learning.store import ModelStore, ModelStoreError

P = G.GradientParams()


def end(theta=0.0, rate=0.0, com=0.0, vel=0.0, step=0.0, cmd=0.0) -> G.StepEnd:
    return G.StepEnd(theta, rate, com, vel, step, cmd)


@pytest.mark.parametrize("source", ["trunk", "com"])
def test_leaning_forward_at_step_end_asks_for_a_longer_step(source):
    forward = end(theta=0.1, rate=0.3, com=0.05, vel=0.3)
    g, xi = G.step_gradient(forward, 0.0, source, P)
    assert g > 0 and xi > 0
    g_back, _ = G.step_gradient(end(theta=-0.1, rate=-0.3, com=-0.05, vel=-0.3), 0.0, source, P)
    assert g_back < 0


@pytest.mark.parametrize("source", ["trunk", "com"])
def test_step_longer_than_commanded_with_usual_trunk_asks_for_a_shorter_one(source):
    g, _ = G.step_gradient(end(step=0.08, cmd=0.04), 0.0, source, P)
    assert g == pytest.approx(-0.04)  # metres: exactly the step-size error


def test_lean_dead_zone_leaves_a_slow_short_step_to_the_step_size_term():
    """After a capture the kinematic gait walks short with the trunk a little back: the full lean term
    cancels the step error, the dead zone asks for the commanded step; a push still drives G."""
    dead = G.GradientParams(lean_deadband=0.03)
    slow = end(com=-0.025, step=0.015, cmd=0.04)  # lean -2.5 cm, step 2.5 cm short
    assert G.step_gradient(slow, 0.0, "com", P)[0] == pytest.approx(0.0, abs=1e-12)
    assert G.step_gradient(slow, 0.0, "com", dead)[0] == pytest.approx(0.025)  # m: longer
    pushed = end(com=0.10, step=0.04, cmd=0.04)
    assert G.step_gradient(pushed, 0.0, "com", dead)[0] == pytest.approx(0.07)  # the lean beyond the zone


def test_gradient_units_and_first_order_value():
    # trunk source, small angles: xi = h theta + (h / omega) theta_dot  [m]
    theta, rate = 0.01, 0.05
    g, _ = G.step_gradient(end(theta=theta, rate=rate), 0.0, "trunk", P)
    assert g == pytest.approx(P.h * theta + P.h / np.sqrt(P.C) * rate, rel=1e-3)


def test_gradient_is_clipped_on_the_falling_step():
    g, _ = G.step_gradient(end(theta=1.0, rate=5.0), 0.0, "trunk", P)
    assert g == P.max_step


def test_capture_point_of_g_predicts_the_fmu_model_divergence():
    """The pendulum-cart model behind G (the one exported as the FMU): a state with positive
    capture point falls forward, one with negative capture point falls backward."""
    for theta, rate in [(0.05, 0.0), (0.0, 0.2), (0.05, -0.1)]:
        xi = pendulum_cart.capture_point(theta, rate, pendulum_cart.PendulumCartParams(l=P.h))
        traj = simulate(pendulum_cart.PendulumCartParams(l=P.h), np.linspace(0, 0.6, 61),
                        lambda t: 0.0, (0.0, 0.0, theta, rate))
        assert np.sign(traj.theta[-1]) == np.sign(xi)


def test_reference_tracks_unpushed_steps_and_ignores_pushed_ones():
    ref = 0.0
    for n in range(40):
        ref = G.update_reference(ref, 0.03, n, P)
    assert ref == pytest.approx(0.03, abs=1e-3)
    assert G.update_reference(ref, 0.2, 40, P) == ref  # a push does not move the reference


def test_timing_gradient_shortens_after_a_large_error_and_relaxes_otherwise():
    assert G.timing_gradient(0.06, 0.0, 0.0, P) < 0
    assert G.timing_gradient(-0.06, 0.0, 0.0, P) < 0  # backward too: step sooner
    assert G.timing_gradient(0.0, 0.0, -0.05, P) == pytest.approx(0.05)  # back toward nominal


def test_signed_timing_steps_sooner_only_where_that_lowers_the_capture_error():
    signed = G.GradientParams(timing_direction=True)
    pushed = end(com=0.05, vel=0.4)  # the CoM diverges forward over the old foot
    assert G.timing_sign(0.06, 0.0, pushed, end(), signed) == 1.0  # too short and falling forward: sooner
    assert G.timing_sign(-0.06, 0.0, pushed, end(), signed) == -1.0  # overshot while still moving forward: later
    assert G.timing_sign(-0.06, 0.0, end(com=-0.05, vel=-0.4), end(), signed) == 1.0  # pushed from the front
    assert G.timing_sign(0.0, 0.06, pushed, end(com=0.05, vel=0.2), signed) == 1.0  # the larger error's axis
    assert G.timing_sign(-0.06, 0.0, pushed, end(), P) == 1.0  # off: always sooner
    assert G.timing_gradient(-0.06, 0.0, 0.0, signed, -1.0) == pytest.approx(P.timing_gain * 0.04)  # s: later


def test_capture_input_tells_a_braked_com_from_a_moving_one():
    """With capture_input the sagittal model sees the CoM capture point too: the same trunk pitch teaches a
    longer step where the CoM still moves forward and nothing where it has stopped."""
    p = LearnerParams(dimensions=("sagittal",), theta_source="trunk", capture_input=True)
    learner = WalkLearner(p)
    run_steps(learner, 6, 0.0, 0.0)
    moving = [features(0.1, 0.0, 0.0, 0.0, "left", 0.01 * i, (0.0, 0.0, 0.0), p, (0.1, 0.0)) for i in range(45)]
    learner.step_end(moving, end(0.1, 0.0, 0.1, 0.0, 0.0, 0.0), end(0.0, 0.0, 0.05, 0.0, 0.11, 0.11))
    at = features(0.1, 0.0, 0.0, 0.0, "left", 0.2, (0.0, 0.0, 0.0), p, (0.1, 0.0))
    still = features(0.1, 0.0, 0.0, 0.0, "left", 0.2, (0.0, 0.0, 0.0), p, (-0.3, 0.0))
    assert learner.models["sagittal"].n_in == 4
    assert query(learner.models, at, p)[0] > 0.01
    assert query(learner.models, still, p)[0] < 0.5 * query(learner.models, at, p)[0]


def run_steps(learner: WalkLearner, n: int, theta: float, rate: float, step: float = 0.0):
    p = learner.params
    for _ in range(n):
        samples = [features(theta, rate, 0.0, 0.0, "left", 0.01 * i, (0.0, 0.0, 0.0), p) for i in range(45)]
        # the CoM leans with the trunk (either theta source sees the same lean)
        com, vel = P.h * np.tan(theta), P.h * rate
        learner.step_end(samples, end(theta, rate, com, vel, step, 0.0), end(0.0, 0.0, 0.05, 0.0, 0.11, 0.11))
    return samples


@pytest.mark.parametrize("source", ["trunk", "com"])
def test_learner_starts_at_zero_and_learns_a_longer_step_where_it_leaned_forward(source):
    learner = WalkLearner(LearnerParams(dimensions=("sagittal",), theta_source=source))
    s = features(0.1, 0.5, 0.0, 0.0, "left", 0.2, (0.0, 0.0, 0.0), learner.params)
    assert query(learner.models, s, learner.params) == (0.0, 0.0, 0.0)
    run_steps(learner, 6, 0.0, 0.0)  # unpushed steps set the reference
    run_steps(learner, 5, 0.1, 0.5)  # then steps ending leaned forward
    dx, dy, dt = query(learner.models, s, learner.params)
    assert dx > 0.01 and dy == 0.0 and dt == 0.0


def test_timing_eta_sets_the_timing_instances_rate_and_leaves_the_footstep_ones_at_eta():
    """The same pushed steps, once with timing_eta 4x eta: the sagittal offset is the same, the timing
    offset (a sooner step, negative) 4x as large: one step from zero teaches eta G."""
    learned = {}
    for timing_eta in (None, 0.4):
        learner = WalkLearner(LearnerParams(dimensions=("sagittal", "timing"), theta_source="com", eta=0.1,
                                            timing_eta=timing_eta))
        run_steps(learner, 6, 0.0, 0.0)
        run_steps(learner, 1, 0.1, 0.5)
        s = features(0.1, 0.5, 0.0, 0.0, "left", 0.2, (0.0, 0.0, 0.0), learner.params)
        learned[timing_eta] = query(learner.models, s, learner.params)
    (dx, _, dt), (dx_fast, _, dt_fast) = learned[None], learned[0.4]
    assert dx > 0.005 and dx_fast == pytest.approx(dx, rel=1e-9)
    assert dt < -0.005 and dt_fast == pytest.approx(4.0 * dt, rel=0.01)


def test_quiet_steps_pull_the_learned_offset_back_to_zero():
    """A correction learned on pushed steps (|G| large) decays on quiet steps (|G| < quiet_band) seen at the
    same inputs, instead of being held there for ever (the update rule alone is an integrator)."""
    learner = WalkLearner(LearnerParams(dimensions=("sagittal",), theta_source="com", eta=0.5))
    s = features(0.1, 0.5, 0.0, 0.0, "left", 0.2, (0.0, 0.0, 0.0), learner.params)
    run_steps(learner, 6, 0.0, 0.0)
    samples = [s] * 20
    pushed = end(0.1, 0.5, P.h * np.tan(0.1), P.h * 0.5, 0.0, 0.0)
    learner.step_end(samples, pushed, end(0.0, 0.0, 0.05, 0.0, 0.11, 0.11))
    learned = query(learner.models, s, learner.params)[0]
    assert learned > 0.02
    # the same trunk state, but the step now catches it: G ~ 0 -> quiet step
    xi = G.capture_point_at_step_end(pushed, "com", P)
    caught = end(0.1, 0.5, P.h * np.tan(0.1), P.h * 0.5, xi - learner.xi_ref["sagittal"], 0.0)
    for _ in range(5):
        grads = learner.step_end(samples, caught, end(0.0, 0.0, 0.05, 0.0, 0.11, 0.11))
    assert abs(G.step_gradient(caught, learner.xi_ref["sagittal"], "com", P)[0]) < P.quiet_band
    assert 0.0 <= query(learner.models, s, learner.params)[0] < 0.5 * learned
    assert grads["sagittal"] < 0.0  # the relaxation target -W


@pytest.mark.parametrize("quiet_target", ["command", "zero"])
def test_quiet_steps_learn_the_steady_step_error_with_the_command_target(quiet_target):
    """A robot that steps 7 mm longer than commanded on every unpushed step, with the usual trunk state, and
    takes the learned offset as told: with ``quiet_target`` "command" W goes to -7 mm without overshooting,
    so that its steps walk the command (most of the way in 120 steps: LWPR's regression averages its past
    targets, so the last millimetres come slowly); with "zero" it stays at zero (that error is below the
    quiet band)."""
    gp = G.GradientParams(quiet_target=quiet_target)
    learner = WalkLearner(LearnerParams(dimensions=("sagittal",), theta_source="com", eta=0.15, gradient=gp))
    bias = 0.007
    s = features(0.0, 0.0, 0.0, 0.0, "left", 0.2, (0.0, 0.0, 0.0), learner.params)
    for _ in range(120):
        w = query(learner.models, s, learner.params)[0]
        learner.step_end([s] * 20, end(0.0, 0.0, 0.0, 0.0, bias + w, 0.0), end(0.0, 0.0, 0.05, 0.0, 0.11, 0.11))
    assert abs(learner.xi_ref["sagittal"]) < 1e-9  # the lean is the usual one: every step is unpushed
    w = query(learner.models, s, learner.params)[0]
    if quiet_target == "command":
        assert -bias - 0.0005 < w < -0.6 * bias
    else:
        assert abs(w) < 1e-4


def test_saved_models_round_trip_and_carry_versions(tmp_path):
    learner = WalkLearner(LearnerParams())
    run_steps(learner, 8, 0.05, 0.2)
    store = ModelStore(tmp_path)
    folder = store.save(learner)
    again = WalkLearner(LearnerParams())
    assert store.restore_into(again)
    s = features(0.05, 0.2, 0.01, 0.0, "right", 0.1, (0.0, 0.0, 0.0), learner.params)
    assert query(again.models, s, again.params) == query(learner.models, s, learner.params)
    assert again.n_updates == learner.n_updates and again.xi_ref == learner.xi_ref
    assert folder.name == f"v{learner.n_updates:08d}" and (folder / "learner.json").read_text().count("biped-learner")


def test_corrupt_model_folder_is_a_clear_error(tmp_path):
    learner = WalkLearner(LearnerParams())
    store = ModelStore(tmp_path)
    folder = store.save(learner)
    (folder / "sagittal.lwpr").write_bytes(b"not a model")
    with pytest.raises(ModelStoreError, match="sagittal.lwpr"):
        store.load()
    (folder / "learner.json").write_text('{"format": "other"}')
    with pytest.raises(ModelStoreError, match="not a biped-learner"):
        store.load()


def test_a_step_with_a_non_finite_value_teaches_nothing():
    learner = WalkLearner(LearnerParams())
    run_steps(learner, 8, 0.05, 0.2)
    s = features(0.05, 0.2, 0.01, 0.0, "right", 0.1, (0.0, 0.0, 0.0), learner.params)
    before, n_updates, refs = query(learner.models, s, learner.params), learner.n_updates, dict(learner.xi_ref)
    samples = [features(0.05, 0.2, 0.0, 0.0, "left", 0.01 * i, (0.0, 0.0, 0.0), learner.params) for i in range(45)]
    bad_sample = [*samples[:-1], features(float("nan"), 0.2, 0.0, 0.0, "left", 0.4, (0.0, 0.0, 0.0), learner.params)]
    good_end = end(0.05, 0.2, 0.02, 0.1, 0.0, 0.0)
    learner.step_end(bad_sample, good_end, end(0.0, 0.0, 0.05, 0.0, 0.11, 0.11))
    learner.step_end(samples, end(0.05, float("inf"), 0.02, 0.1, 0.0, 0.0), end(0.0, 0.0, 0.05, 0.0, 0.11, 0.11))
    assert learner.rejected_steps == 2
    assert (query(learner.models, s, learner.params), learner.n_updates, learner.xi_ref) == (before, n_updates, refs)


def test_a_learner_that_is_not_finite_is_never_saved_nor_loaded(tmp_path):
    learner = WalkLearner(LearnerParams())
    run_steps(learner, 8, 0.05, 0.2)
    store = ModelStore(tmp_path)
    folder = store.save(learner)
    sub = learner.models["sagittal"].subs[0]
    assert sub.n > 0
    fields = sub.export()
    name = sorted(fields)[0]
    fields[name] = fields[name].copy()
    fields[name].flat[0] = np.nan
    sub.restore(sub.n, sub.n_pruned, fields)
    with pytest.raises(ModelStoreError, match="not finite"):
        store.save(learner)
    learner.models["sagittal"].save(folder / "sagittal.lwpr")  # a NaN model on disk, as an old bug could leave it
    with pytest.raises(ModelStoreError, match=f"not finite .*model sagittal, output 0, field {name}"):
        store.load()


def test_lateral_learner_mirrors_between_feet():
    learner = WalkLearner(LearnerParams(dimensions=("lateral",)))
    p = learner.params
    for k in range(16):  # 6 quiet steps set the reference, then steps that end leaning outward
        lean = 0.05 if k >= 6 else 0.0
        for support, sign in (("left", -1.0), ("right", 1.0)):
            samples = [features(0.0, 0.0, sign * lean, 0.0, support, 0.01 * i, (0, 0, 0), p) for i in range(45)]
            learner.step_end(samples, end(), end(lean, 0.0, 0.05 + lean, 0.0, 0.11, 0.11))
    left = query(learner.models, features(0.0, 0.0, -0.05, 0.0, "left", 0.2, (0, 0, 0), p), p)[1]
    right = query(learner.models, features(0.0, 0.0, 0.05, 0.0, "right", 0.2, (0, 0, 0), p), p)[1]
    assert left == pytest.approx(-right) and right > 0.005  # outward: toward the swing side


def test_learned_offsets_stay_within_their_limits():
    learner = WalkLearner(LearnerParams())
    p = learner.params
    run_steps(learner, 6, 0.0, 0.0)
    run_steps(learner, 30, 0.3, 3.0)  # falling forward step after step: G saturates every time
    dx, dy, dt = query(learner.models, features(0.3, 3.0, 0.0, 0.0, "left", 0.2, (0.0, 0.0, 0.0), p), p)
    assert 0.05 < dx <= p.max_step_offset and abs(dy) <= p.max_step_offset and -p.max_time_offset <= dt < 0


def test_the_falling_step_teaches_a_longer_step():
    from interfaces import FallEvent, StateEstimate, WalkCommand
    from services.learning.service import LearningNode, step_ends

    learner = WalkLearner(LearnerParams())
    node = LearningNode(learner.params, learner.models)
    cmd = WalkCommand(tick=0, t=0.0, mode="learned_only")
    falling = StateEstimate(tick=5, t=0.05, pitch=0.3, roll=0.0, pitch_rate=1.5, roll_rate=0.0, support="left",
                            com=[0.12, 0.05, 0.4], com_vel=[0.8, 0.0, 0.0], swing_foot=[0.0, -0.11, 0.02],
                            time_in_step=0.2, step_index=3, episode=1)
    node.tick(falling, cmd)
    job = node.fall_job(FallEvent(tick=6, t=0.06, reason="tilt", episode=1), cmd)
    samples, ev = job.samples, job.event
    sagittal, _ = step_ends(ev, learner.params.gradient.foot_separation)
    g, _ = G.step_gradient(sagittal, 0.0, learner.params.theta_source, learner.params.gradient)
    assert len(samples) == 1 and g == learner.params.gradient.max_step  # clipped, but it does learn
    assert node.fall_job(FallEvent(tick=6, t=0.06, reason="tilt", episode=2), cmd) is None  # another episode


def test_reference_ignores_steps_that_do_not_walk_the_command():
    """Walking forward, the start-up ramp's short steps must not set the reference (else G asks for longer
    steps on every steady step): only steps with |S_E - S~| < ref_gate count."""
    learner = WalkLearner(LearnerParams(dimensions=("sagittal",), theta_source="com"))
    lateral = end(0.0, 0.0, 0.05, 0.0, 0.11, 0.11)
    for _ in range(10):  # ramp: steps of 0.01 m while 0.06 m is commanded, capture point of the slow gait
        learner.step_end([], end(0.0, 0.0, 0.01, 0.0, 0.01, 0.06), lateral)
    assert learner.n_reference["sagittal"] == 0 and learner.n_updates == 0
    for _ in range(10):  # steady: the command is walked
        learner.step_end([], end(0.0, 0.0, 0.03, 0.3, 0.06, 0.06), lateral)
    xi = G.capture_point_at_step_end(end(0.0, 0.0, 0.03, 0.3, 0.06, 0.06), "com", P)
    assert learner.xi_ref["sagittal"] == pytest.approx(xi, abs=1e-9)
    g, _ = G.step_gradient(end(0.0, 0.0, 0.03, 0.3, 0.06, 0.06), learner.xi_ref["sagittal"], "com", P)
    assert abs(g) < 1e-9


def _state(tick: int, episode: int = 1, time_in_step: float = 0.1):
    from interfaces import StateEstimate

    return StateEstimate(tick=tick, t=tick * 0.01, pitch=0.01, roll=0.0, pitch_rate=0.1, roll_rate=0.0,
                         support="left", com=[0.01, 0.05, 0.45], com_vel=[0.1, 0.0, 0.0],
                         swing_foot=[0.0, -0.11, 0.0], time_in_step=time_in_step, step_index=1, episode=episode)


def _step_event(tick: int, episode: int = 1):
    from interfaces import StepEvent

    return StepEvent(tick=tick, t=tick * 0.01, step_index=0, new_support="right", theta_pitch_e=0.0,
                     theta_roll_e=0.0, theta_rate_pitch_e=0.0, theta_rate_roll_e=0.0, step_size=[0.0, -0.11, 0.0],
                     duration=0.45, commanded=[0.0, 0.0, 0.0], com=[0.0, 0.05, 0.45], com_vel=[0.0, 0.0, 0.0],
                     episode=episode)


def test_a_step_owns_the_samples_of_its_ticks_whatever_the_arrival_order():
    """The exchange tick's state belongs to the new step, also when the StepEvent of that tick comes first."""
    from interfaces import WalkCommand
    from services.learning.service import LearningNode

    cmd = WalkCommand(tick=0, t=0.0, mode="learned_only")
    counts = []
    for state_first in (True, False):
        node = LearningNode(LearnerParams(), WalkLearner().models)
        for k in range(10, 20):
            node.tick(_state(k), cmd)
        if state_first:
            node.tick(_state(20, time_in_step=0.0), cmd)
        job = node.step_job(_step_event(20), cmd)
        if not state_first:
            node.tick(_state(20, time_in_step=0.0), cmd)
        counts.append((len(job.samples), len(node.samples), job.due))
        assert node.step_job(_step_event(20), cmd) is None  # a replay of the same event: learned once
    assert counts == [(10, 1, 23), (10, 1, 23)]  # due: update_latency 0.03 s = 3 ticks after the exchange


def test_lockstep_swaps_the_models_exactly_at_the_due_tick_and_waits_for_them():
    import threading

    from interfaces import WalkCommand
    from services.learning.service import LearningNode, UpdateJob

    cmd = WalkCommand(tick=0, t=0.0, mode="learned_only")
    old, new = WalkLearner().models, {"new": True}
    node = LearningNode(LearnerParams(), old)
    seq = node.expect(UpdateJob([], _step_event(20), due=23))
    node.deliver(seq, new, 1)  # ready early: still not in use before tick 23
    node.tick(_state(22), cmd)
    assert node.models is old and node.n_updates == 0
    node.swap_due(23)
    assert node.models is new and node.n_updates == 1

    node = LearningNode(LearnerParams(), old)
    seq = node.expect(UpdateJob([], _step_event(20), due=23))
    threading.Timer(0.2, node.deliver, args=(seq, new, 1)).start()  # the worker is slow
    node.swap_due(23)  # blocks until the delivery
    assert node.models is new

    node = LearningNode(LearnerParams(), old, lockstep=False)  # real time: as soon as delivered
    seq = node.expect(UpdateJob([], _step_event(20), due=23))
    node.swap_due(21)
    assert node.models is old
    node.deliver(seq, new, 1)
    node.swap_due(21)
    assert node.models is new

    node = LearningNode(LearnerParams(), old, wait_timeout=0.05)  # the worker died: give up, count it
    node.expect(UpdateJob([], _step_event(20), due=23))
    node.swap_due(23)
    node.swap_due(24)  # does not wait again
    assert node.models is old and node.late_updates == 1


def test_the_robot_on_the_floor_teaches_nothing():
    """After the fall tick (the plant runs on until the reset) neither states nor steps are learned from."""
    from interfaces import FallEvent, WalkCommand
    from services.learning.service import LearningNode

    cmd = WalkCommand(tick=0, t=0.0, mode="learned_only")
    node = LearningNode(LearnerParams(), WalkLearner().models)
    for k in range(10, 30):  # the fall comes at tick 25; the event is handled after the state of tick 29
        node.tick(_state(k), cmd)
    job = node.fall_job(FallEvent(tick=25, t=0.25, reason="tilt", episode=1), cmd)
    assert len(job.samples) == 15 and job.event.tick == 25 and job.due == 28
    assert node.step_job(_step_event(31), cmd) is None
    assert node.fall_job(FallEvent(tick=25, t=0.25, reason="tilt", episode=1), cmd) is None  # once per episode
    node.tick(_state(5, episode=2), cmd)  # the next episode learns again
    assert node.step_job(_step_event(9, episode=2), cmd) is not None


def test_learner_parameters_come_from_their_section_of_biped_params():
    from services.runtime.params import ParamsError, section_from_env

    env = {"BIPED_PARAMS": '{"learner": {"gradient": {"quiet_band": 0.01}, "dimensions": ["sagittal"]}}'}
    p = section_from_env("learner", LearnerParams, env)
    assert (p.gradient.quiet_band, p.dimensions, p.eta) == (0.01, ("sagittal",), LearnerParams().eta)
    for bad, message in (('{"learner": {"bogus": 1}}', "learner: Object contains unknown field `bogus`"),
                         ('{"learner": {"dimensions": ["pitch"]}}', r"learner.dimensions\[0\]: Invalid enum value 'pitch'"),
                         ('{"learner": {"gradient": {"x": 1}}}', "learner.gradient: Object contains unknown field `x`"),
                         ('{"learner": {"eta": -0.1}}', r"learner.eta: Expected `float` > 0.0"),
                         ('{"learning": {}}', r"unknown sections \['learning'\]")):
        with pytest.raises(ParamsError, match=message):
            section_from_env("learner", LearnerParams, {"BIPED_PARAMS": bad})


def test_exploration_disturbs_every_nth_step_reproducibly_and_the_disturbed_step_teaches_nothing():
    """Self-exploration: from step ``start`` every ``every``-th step of an episode gets a random offset, the
    same for the same (seed, episode, step); it is added to the learned offsets only while learning, and the
    explored step's samples teach nothing (its step-size error is the learner's own), the next step's do."""
    from msgspec.structs import replace

    from interfaces import WalkCommand
    from services.learning.learner import ExploreParams, exploration
    from services.learning.service import LearningNode

    ex = ExploreParams(step=0.05, lateral=0.02, time=0.04, every=3, start=2, seed=7)
    drawn = [exploration(ex, 1, k, 0.45) for k in range(9)]
    assert [d is not None for d in drawn] == [False, False, True, False, False, True, False, False, True]
    assert drawn[2] == exploration(ex, 1, 2, 0.45) != exploration(ex, 2, 2, 0.45)
    assert all(abs(d[0]) <= 0.05 and abs(d[1]) <= 0.02 and abs(d[2]) <= 0.04 for d in drawn if d)
    assert exploration(ExploreParams(), 1, 2, 0.45) is None  # all limits 0: no exploration

    def walk(learning: bool, from_episode: int = 0):
        """Steps 0-3 of episode 1 (support alternating every 10 ticks): offsets per tick, jobs per step."""
        p = LearnerParams(explore=replace(ex, every=2, start=1))
        node = LearningNode(p, WalkLearner(p).models)
        cmd = WalkCommand(tick=0, t=0.0, mode="learned", learning=learning, from_episode=from_episode)
        offsets, jobs = [], []
        for step in range(4):
            for k in range(10):
                tick = 10 * step + k
                state = replace(_state(tick), support="left" if step % 2 == 0 else "right")
                offsets.append(node.tick(state, cmd))
            jobs.append(node.step_job(_step_event(10 * step + 10), cmd))
        return node, offsets, jobs

    node, offsets, jobs = walk(learning=True)
    assert node.explored_steps == 2  # steps 1 and 3
    d1 = exploration(node.params.explore, 1, 1, node.params.nominal_step_time)
    assert offsets[10].d_step[0] == pytest.approx(d1[0]) and offsets[10].d_time == pytest.approx(d1[2])
    assert offsets[10].d_step[1] == pytest.approx(d1[1])  # outward = +y: the right foot supports, the left swings
    assert offsets[5].d_step == [0.0, 0.0] and offsets[25].d_step == [0.0, 0.0]  # steps 0 and 2: untouched
    assert jobs[0] is not None and jobs[2] is not None and jobs[1] is None and jobs[3] is None
    for frozen in (dict(learning=False), dict(learning=True, from_episode=2)):  # frozen, or not yet learning
        node, offsets, jobs = walk(**frozen)  # neither explores nor learns
        assert node.explored_steps == 0 and all(o.d_step == [0.0, 0.0] and o.d_time == 0.0 for o in offsets)
        assert jobs == [None] * 4
    assert walk(learning=True, from_episode=1)[0].explored_steps == 2  # from this episode on: learns at once


def test_an_ankle_burst_pushes_the_robot_through_its_support_ankle_and_its_step_teaches():
    """An ankle-only exploration: the burst is published as ``d_ankle`` for ``burst`` s from its drawn time
    within the step, the motion node adds it to the support ankle's pitch target (within the URDF limits),
    and the step teaches as a pushed step does."""
    from msgspec.structs import replace

    from interfaces import SensorFrame, WalkCommand
    from interfaces.robot import JOINT_NAMES
    from model.robot import joint_limits
    from services.learning.learner import ExploreParams, exploration
    from services.learning.service import LearningNode
    from services.motion.service import MotionNode

    p = LearnerParams(explore=ExploreParams(ankle=0.2, burst=0.1, every=2, start=1, seed=3))
    node = LearningNode(p, WalkLearner(p).models)
    cmd = WalkCommand(tick=0, t=0.0, mode="learned", learning=True)
    for k in range(10):
        node.tick(_state(k, time_in_step=0.01 * k), cmd)
    assert node.step_job(_step_event(10), cmd) is not None
    d = exploration(p.explore, 1, 1, p.nominal_step_time)
    assert d.teaches and 0.0 <= d.burst_at <= p.nominal_step_time - 0.1 and 0.0 < abs(d.ankle) <= 0.2
    burst = []
    for k in range(45):
        out = node.tick(replace(_state(10 + k, time_in_step=0.01 * k), support="right"), cmd)
        burst.append(out.d_ankle)
        assert out.d_step == [0.0, 0.0] and out.d_time == 0.0
    on = [k for k, a in enumerate(burst) if a != 0.0]
    assert len(on) in (10, 11) and all(burst[k] == d.ankle for k in on)
    assert on[0] == pytest.approx(d.burst_at / 0.01, abs=1.0)
    assert node.step_job(_step_event(55), cmd) is not None  # the bursted step teaches

    motion = MotionNode()
    frame = SensorFrame(tick=1, t=0.01, joint_pos=[0.0] * 12, joint_vel=[0.0] * 12, imu_quat=[1.0, 0.0, 0.0, 0.0],
                        imu_gyro=[0.0] * 3, imu_acc=[0.0, 0.0, 9.81], episode=1)
    plain = motion.tick(frame, cmd, offsets=out)
    motion = MotionNode()
    pushed = motion.tick(frame, cmd, offsets=replace(out, d_ankle=0.5))
    i = JOINT_NAMES.index(f"{pushed.support[0]}_ankle_pitch")
    assert pushed.positions[i] == min(plain.positions[i] + 0.5, joint_limits()["upper"][i])
    assert [a for j, a in enumerate(pushed.positions) if j != i] == [a for j, a in enumerate(plain.positions) if j != i]
