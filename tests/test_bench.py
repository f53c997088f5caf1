"""The benchmark commands' pure helpers."""

import numpy as np
import pytest

from bench.push_sweep import step_time_bins


def test_push_sweep_bins_pushes_by_time_in_step():
    results = [{"time_in_step": 0.05, "survived": True}, {"time_in_step": 0.15, "survived": False},
               {"time_in_step": 0.1, "survived": True}, {"time_in_step": 0.35, "survived": True},
               {"time_in_step": None, "survived": True}]  # None: pushed before the first step ended
    assert step_time_bins(results) == {"0.0-0.1": [1, 1], "0.1-0.2": [1, 2], "0.2-0.3": [0, 0], "0.3-": [1, 1]}


def test_ablation_variants_name_outputs_of_the_saved_learner():
    from bench.ablation import default_variants, variant_dimensions
    from orchestrator.arguments import UsageError

    learned = ("sagittal", "timing")
    assert default_variants(learned) == ["analytic", "all", "timing", "sagittal"]
    assert variant_dimensions("timing+sagittal", learned) == ("sagittal", "timing")
    assert variant_dimensions("analytic", learned) is None and variant_dimensions("all", learned) == learned
    for bad, says in (("lateral", "does not learn lateral"), ("sideways", "outputs are"),
                      ("timing+timing", "each once")):
        with pytest.raises(UsageError, match=says):
            variant_dimensions(bad, learned)


@pytest.mark.integration
def test_ablation_pairs_each_variant_with_analytic_push_for_push(tmp_path):
    """A learner that learned nothing is the analytic controller: the same trial and target phase give the
    same outcome on every push. One whose sagittal model answers ~6 cm acts only through the variants that
    use its sagittal output."""
    from bench.ablation import ablation
    from orchestrator.params import StackParams
    from services.learning.learner import LearnerParams, WalkLearner
    from services.learning.store import ModelStore

    params = LearnerParams(dimensions=("sagittal", "timing"))
    zero = WalkLearner(params)
    ModelStore(tmp_path / "zero").save(zero)
    trained = WalkLearner(params)
    rng = np.random.default_rng(0)
    for _ in range(200):
        trained.models["sagittal"].update(rng.uniform(-2, 2, trained.models["sagittal"].norm_in.size), [0.06])
    trained.n_updates = 1
    ModelStore(tmp_path / "trained").save(trained)
    grid = dict(impulses=[4.4], pushes=2, parts=2, workers=2)

    same = ablation(tmp_path / "zero", StackParams(), ["all"], **grid)["variants"]
    assert same["analytic"]["pushes"] == same["all"]["pushes"] == 4
    assert same["all"]["only_analytic"] == same["all"]["only_this"] == 0
    assert same["all"]["by_part"] == same["analytic"]["by_part"]
    assert same["all"]["mean_max_step_offset_m"] == 0.0 and same["all"]["mean_offsets_by_part"] == [[0.0, 0.0]] * 2
    length, width = same["analytic"]["quiet_step_m"]  # walking in place: short steps, about the feet's separation
    assert abs(length) < 0.03 and 0.05 < width < 0.15 and same["all"]["quiet_step_m"] == [length, width]

    acts = ablation(tmp_path / "trained", StackParams(), ["sagittal", "timing"], **{**grid, "pushes": 1})["variants"]
    assert acts["sagittal"]["mean_max_step_offset_m"] > 0.03
    assert all(dx > 0.03 and dt == 0.0 for dx, dt in acts["sagittal"]["mean_offsets_by_part"])
    assert acts["timing"]["mean_max_step_offset_m"] == 0.0 and acts["timing"]["mean_min_time_offset_s"] == 0.0
    assert acts["timing"]["by_part"] == acts["analytic"]["by_part"]  # its timing model answers zero


def test_headroom_cell_policy_is_scored_on_the_pushes_it_was_not_chosen_on():
    """An offset that survives only the even pushes of a cell is chosen there and scored on the odd ones,
    where it falls: luck on the choosing half does not count."""
    from bench.headroom import _cell_policy

    zero, lucky, good = (0.0, 0.0), (0.1, 0.0), (0.0, -0.05)
    done = {(0, 4.0, i): {zero: True, lucky: i % 2 == 1, good: i >= 2} for i in range(4)}
    fell, chosen = _cell_policy(done, [zero, lucky, good], parts=1, impulses=[4.0])
    # scored on even i (chosen on odd: zero 2, lucky 2, good 1 fall) -> good; scored on odd (chosen on even:
    # zero 2, lucky 0, good 1) -> lucky, which falls on both odd pushes
    assert chosen == [[0, 4.0, 0, *good], [0, 4.0, 1, *lucky]]
    assert fell == {(0, 4.0, 0): False, (0, 4.0, 2): True, (0, 4.0, 1): True, (0, 4.0, 3): True}


def test_headroom_holds_an_offset_from_the_push_for_its_hold():
    from bench.headroom import HeldOffsets
    from interfaces import StateEstimate, WalkCommand

    node, command = HeldOffsets(), WalkCommand(tick=0, t=0.0, mode="learned", step_size=[0.0, 0.0, 0.0])
    node.hold_from(10, 0.05, -0.02, 3)

    def answer(tick):
        off = node.tick(StateEstimate(tick=tick, t=tick * 0.01, pitch=0.0, roll=0.0, pitch_rate=0.0, roll_rate=0.0,
                                      support="left", com=[0.0, 0.0, 0.45], com_vel=[0.0, 0.0, 0.0],
                                      swing_foot=[0.0, -0.1, 0.0], time_in_step=0.1, step_index=3), command)
        return off.d_step, off.d_time

    assert [answer(t) for t in (9, 10, 12, 13)] == [([0.0, 0.0], 0.0), ([0.05, 0.0], -0.02), ([0.05, 0.0], -0.02),
                                                    ([0.0, 0.0], 0.0)]
    assert node.step_job() is None and node.fall_job() is None


@pytest.mark.integration
def test_headroom_forks_the_analytic_trial_at_the_push():
    """The grid point (0, 0) of every forked copy is the analytic controller on that trial, push for push; a
    10 cm footstep offset held through the capture step changes what happens."""
    from bench.ablation import episode as ablation_episode, target_phase, trial_seed
    from bench.headroom import headroom
    from orchestrator.params import StackParams

    out = headroom(StackParams(), [0.0, 0.1], [0.0], 1.0, [4.6], pushes=2, parts=2, workers=2)
    analytic = [ablation_episode((None, StackParams(), "", 4.6, trial_seed(0, i), target_phase(0, k, i, 2), 6.0, 3.0))
                for k in range(2) for i in range(2)]
    assert out["not_pushed"] == 0 and out["analytic"]["pushes"] == 4
    assert out["analytic"]["by_part"] == [[sum(r["fell"] for r in analytic[2 * k:2 * k + 2]), 2] for k in range(2)]
    offset = next(o for o in out["per_offset"] if o["dx"] == 0.1)
    assert offset["only_analytic"] + offset["only_this"] > 0
    assert out["any_offset"]["rescued"] == out["analytic"]["falls"] - out["any_offset"]["falls"]
