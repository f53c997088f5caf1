"""The benchmark commands' pure helpers."""

from bench.push_sweep import step_time_bins


def test_push_sweep_bins_pushes_by_time_in_step():
    results = [{"time_in_step": 0.05, "survived": True}, {"time_in_step": 0.15, "survived": False},
               {"time_in_step": 0.1, "survived": True}, {"time_in_step": 0.35, "survived": True},
               {"time_in_step": None, "survived": True}]  # None: pushed before the first step ended
    assert step_time_bins(results) == {"0.0-0.1": [1, 1], "0.1-0.2": [1, 2], "0.2-0.3": [0, 0], "0.3-": [1, 1]}
