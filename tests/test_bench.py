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
    assert same["all"]["mean_max_step_offset_m"] == 0.0
    length, width = same["analytic"]["quiet_step_m"]  # walking in place: short steps, about the feet's separation
    assert abs(length) < 0.03 and 0.05 < width < 0.15 and same["all"]["quiet_step_m"] == [length, width]

    acts = ablation(tmp_path / "trained", StackParams(), ["sagittal", "timing"], **{**grid, "pushes": 1})["variants"]
    assert acts["sagittal"]["mean_max_step_offset_m"] > 0.03
    assert acts["timing"]["mean_max_step_offset_m"] == 0.0 and acts["timing"]["mean_min_time_offset_s"] == 0.0
    assert acts["timing"]["by_part"] == acts["analytic"]["by_part"]  # its timing model answers zero
