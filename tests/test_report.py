"""Campaign report: Wilson interval, logistic J50 fit, figures and markdown
from a synthetic results database with a known logistic fall law."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from orchestrator.provenance import environment, environment_label
from orchestrator.report import (choose_bins, fall_curve, fit_logistic, paired_falls, paired_return,
                                 paired_step_error, step_profile, steps_to_settle, wilson_interval, write_report)
from orchestrator.report.stats import return_step
from orchestrator.results import PushResult, ResultStore

TRUE_J50 = {"analytic": 1.0, "learned": 3.0}  # N·s
SLOPE = 4.0  # 1/(N·s)
N_PUSHES = 300
N_INVALID = 5
N_SAFE = 40  # pushes of the mode that never falls
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _push(mode: str, i: int, impulse: float, fell: bool, valid: bool = True, steps: list[dict] = ()) -> PushResult:
    return PushResult(mode=mode, push_index=i, trial_id=1, impulse=float(impulse), direction=(1.0, 0.0),
                      duration=0.1, at_tick=100 * i, phase=0.5, valid=valid, fell=fell,
                      time_to_fall=0.8 if fell else None, max_tilt=0.1,
                      step_sizes=[[s["size_x"], s["size_y"]] for s in steps], steps=list(steps))


def _steps(rng: np.random.Generator, e0: float) -> list[dict]:
    """Five steps whose sagittal error decays from e0 (m) by 0.4 per step."""
    return [{"step_index": 10 + k, "t_after_push": 0.4 * (k + 1), "size_x": 0.05 + e, "size_y": 0.0,
             "duration": 0.4, "commanded_x": 0.05, "theta_pitch_e": 0.5 * e, "theta_roll_e": 0.0}
            for k, e in enumerate(e0 * 0.4 ** np.arange(5) + rng.normal(0, 0.001, 5))]


@pytest.fixture(scope="module")
def campaign(tmp_path_factory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("campaign")
    store = ResultStore(out)
    store.write_campaign("synthetic", "campaigns/synthetic.toml", "ab" * 32, "v0-test", {}, {}, "services")
    rng = np.random.default_rng(1234)
    for mode, j50 in TRUE_J50.items():
        j = rng.uniform(0.0, 4.0, N_PUSHES)
        fell = rng.random(N_PUSHES) < 1 / (1 + np.exp(-SLOPE * (j - j50)))
        for i, (ji, fi) in enumerate(zip(j, fell)):
            store.write_push(_push(mode, i, ji, bool(fi), steps=[] if fi else _steps(rng, 0.02 * ji)))
        # invalid pushes: falls at a tiny impulse; counted, they would pull J50 down
        for i in range(N_INVALID):
            store.write_push(_push(mode, N_PUSHES + i, 0.1, True, valid=False))
    for i, ji in enumerate(np.linspace(0.5, 2.0, N_SAFE)):
        store.write_push(_push("open_loop", i, ji, False))
    store.close()
    return out, write_report(out)


def test_wilson_known_cases():
    lo, hi = wilson_interval(0, 10)
    assert lo == 0.0 and hi == pytest.approx(0.2775, abs=5e-4)
    lo, hi = wilson_interval(10, 10)
    assert hi == 1.0 and lo == pytest.approx(1 - 0.2775, abs=5e-4)
    lo, hi = wilson_interval(5, 10)
    assert (lo, hi) == pytest.approx((0.2366, 0.7634), abs=5e-4)
    assert all(np.isnan(wilson_interval(0, 0)))


def test_fall_curve_bins_and_counts():
    j = np.array([1.0, 1.0, 2.0, 2.0, 2.0, 3.0])
    y = np.array([0, 0, 0, 1, 1, 1], dtype=bool)
    edges = choose_bins(j)  # a fixed list of impulses: one bin per value
    c = fall_curve(j, y, edges)
    assert c.centre.tolist() == [1.0, 2.0, 3.0]
    assert c.n.tolist() == [2, 3, 1] and c.falls.tolist() == [0, 2, 1]
    assert c.p == pytest.approx([0.0, 2 / 3, 1.0])
    assert np.all(c.ci_lo <= c.p) and np.all(c.p <= c.ci_hi)
    assert fall_curve(np.linspace(0, 1, 50), np.zeros(50, bool), 10).n.sum() == 50  # top edge included


def test_fit_recovers_j50_with_ci(campaign):
    _, summary = campaign
    for mode, truth in TRUE_J50.items():
        s = summary[mode]
        lo, hi = s["j50_ci"]
        assert lo < truth < hi, (mode, s["j50"], lo, hi)
        assert abs(s["j50"] - truth) < (hi - lo) / 2
        assert hi - lo < 0.5
        assert s["b"] == pytest.approx(SLOPE, rel=0.4)
    assert summary["learned"]["j50_ci"][0] > summary["analytic"]["j50_ci"][1]


def test_paired_falls_exact_mcnemar():
    pf = paired_falls({i: False for i in range(10)} | {"x": True}, {i: i < 6 for i in range(10)})
    assert (pf.pairs, pf.only_first, pf.only_second) == (10, 0, 6)
    assert pf.p_value == pytest.approx(2 / 2 ** 6)  # all 6 discordant pushes one way
    assert paired_falls({1: True, 2: False}, {1: False, 2: True}).p_value == 1.0
    assert paired_falls({1: True}, {1: True}).p_value == 1.0  # no discordant push: no evidence


def test_report_pairs_the_modes_push_by_push(campaign):
    out, summary = campaign
    paired = summary["learned"]["paired_vs_analytic"]
    assert paired["pairs"] == N_PUSHES  # the invalid pushes are not paired
    assert paired["only_first"] > 3 * paired["only_second"] and paired["p_value"] < 1e-6  # J50 1 vs 3 N·s
    assert summary["analytic"]["paired_vs_open_loop"]["pairs"] == N_SAFE
    assert "| analytic vs learned | 300 |" in (out / "report.md").read_text()


def test_invalid_rows_excluded(campaign):
    _, summary = campaign
    for mode in TRUE_J50:
        assert summary[mode]["pushes"] == N_PUSHES
        assert summary[mode]["invalid"] == N_INVALID


def test_mode_without_falls(campaign):
    out, summary = campaign
    s = summary["open_loop"]
    assert s["falls"] == 0 and s["j50"] is None and s["j50_ci"] == [None, None]
    assert s["j50_label"].startswith("> 2.00") and "max tested" in s["j50_label"]
    assert "max tested" in (out / "report.md").read_text(encoding="utf-8")
    assert fit_logistic([1.0, 2.0], [True, True]).note == "< min tested"
    assert fit_logistic([], []).j50 is None


def test_perfect_separation_is_finite():
    f = fit_logistic([0.5, 1.0, 1.5, 2.5, 3.0, 3.5], [0, 0, 0, 1, 1, 1])
    assert np.isfinite(f.b) and 1.5 < f.j50 < 2.5
    assert f.j50_ci[0] < f.j50 < f.j50_ci[1]


def test_files_written(campaign):
    out, summary = campaign
    for key in ("figure", "fig5"):
        png = Path(summary[key])
        assert png.parent == out and png.stat().st_size > 1000
        assert png.read_bytes()[:8] == PNG_MAGIC
    json.dumps(summary)  # plain values only
    md = Path(summary["report"]).read_text(encoding="utf-8")
    for text in ("synthetic", "ab" * 32, "v0-test", "fig4_fall_probability.png", "fig5_after_push.png",
                 "| analytic | 300 | 5 |", "### Step error push by push", "| analytic vs learned |",
                 f"- environment of the orchestrator (the services may run in another): {environment_label(environment())}\n"):
        assert text in md


def test_after_push_profile(campaign):
    _, summary = campaign
    # error 0.02 J, 0.4 per step: the learned mode survives larger pushes -> larger first error
    assert 0 < summary["analytic"]["error_first3_mean"] < summary["learned"]["error_first3_mean"]
    assert summary["analytic"]["steps_to_1cm"] in (1, 2)
    capture, _ = summary["learned"]["step_error_vs_analytic"]  # the pushes both survived, push by push
    assert capture["pushes"] > 50 and capture["first_step"] == 1 and capture["ci"][0] < capture["difference"]
    pr = step_profile([np.array([[0.03, 0.0], [0.015, 0.0], [0.005, 0.0]]), np.array([[0.03, 0.0], [0.0, 0.0]])])
    assert pr.n.tolist() == [2, 2, 1] and np.isnan(pr.err_std[2])
    assert steps_to_settle(pr) == 2
    # a last step that only 1 of 4 pushes reaches does not decide (the window ended mid-step for the rest)
    ok = np.array([[0.03, 0.0], [0.005, 0.0]])
    pr = step_profile([ok, ok, ok, np.array([[0.03, 0.0], [0.005, 0.0], [0.05, 0.0]])])
    assert pr.n.tolist() == [4, 4, 1] and steps_to_settle(pr) == 2
    assert steps_to_settle(pr, min_share=0.0) is None


def test_paired_step_error_compares_the_same_pushes_span_by_span():
    rng = np.random.default_rng(7)

    def push(capture: float) -> np.ndarray:  # 3 capture steps of error ``capture`` (m), then 6 of noise
        e = np.r_[np.full(3, capture), np.zeros(6)] + rng.normal(0.0, 0.002, 9)
        return np.c_[e, np.zeros(9)]

    first = {(0, i): push(0.06) for i in range(40)}
    second = {(0, i): push(0.04) for i in range(40)}
    second[(0, 40)] = push(0.0)  # a push only the second mode survived: not paired
    second[(0, 0)] = np.c_[np.full(2, 0.04), np.zeros(2)]  # no step in the second span: out of it only
    capture, back = paired_step_error(first, second)
    assert (capture.first_step, capture.last_step, capture.pushes, back.pushes) == (1, 3, 40, 39)
    assert capture.first == pytest.approx(0.06, abs=1e-3) and capture.second == pytest.approx(0.04, abs=1e-3)
    assert capture.ci[0] < capture.difference < capture.ci[1] < -0.015 and capture.p_value < 1e-6
    assert back.ci[0] < 0.0 < back.ci[1] and back.p_value > 0.01  # the same return: no difference
    none, _ = paired_step_error({(0, 0): push(0.06)}, {(0, 0): push(0.04)})
    assert none.pushes == 1 and np.isnan(none.p_value) and np.isnan(none.ci[0])


def test_empty_database(tmp_path):
    ResultStore(tmp_path).close()
    summary = write_report(tmp_path)
    assert Path(summary["figure"]).read_bytes()[:8] == PNG_MAGIC and summary["fig5"] is None
    with pytest.raises(FileNotFoundError):
        write_report(tmp_path / "missing")


def test_no_steps_no_fig5(tmp_path):
    store = ResultStore(tmp_path)
    for i, ji in enumerate(np.linspace(0.0, 2.0, 20)):
        store.write_push(_push("analytic", i, ji, bool(ji > 1.0)))
    store.write_push(_push("learned", 0, 1.0, True, valid=False))  # a mode with invalid pushes only
    store.close()
    summary = write_report(tmp_path)
    assert summary["learned"]["pushes"] == 0 and summary["learned"]["j50"] is None
    assert summary["fig5"] is None and not (tmp_path / "fig5_after_push.png").exists()
    assert summary["analytic"]["falls"] == 10 and 0.9 < summary["analytic"]["j50"] < 1.1


def test_learning_curve_counts_falls_before_first_survival():
    from orchestrator.report import learning_curve

    c = learning_curve({0: [True, True, False, False, True], 1: [False, False, False], 2: [True, False, False]})
    assert c["falls_before_first_survival"] == [2, 0, 1]
    assert c["median_falls_before_first_survival"] == 1.0
    assert c["fall_rate"][0] == pytest.approx(2 / 3) and c["n"] == [3, 3, 3, 1, 1]
    assert c["later_fall_rate"] == pytest.approx(1 / 5)  # after first survival: [F, T], [F, F], [F]
    assert c["fall_rate_from"] == pytest.approx(1 / 2) and c["pushes_from"] == 2  # pushes 4 and 5 of run 0
    split = learning_curve({0: [True, False, False, True, False]}, {0: [False, False, True, True, False]})
    assert split["later_following"] == [1, 2] and split["later_new_trial"] == [0, 1]
    never = learning_curve({0: [True, True], 1: [False]})
    assert never["falls_before_first_survival"] == [None, 0] and never["median_falls_before_first_survival"] is None


def _store(out: Path, fell_of, file_hash: str = "cd" * 32, backend: str = "attached a") -> Path:
    store = ResultStore(out)
    store.write_campaign("two", "campaigns/two.toml", file_hash, "v0-test", {}, {}, backend)
    for i in range(40):
        store.write_push(_push("analytic", i, 1.5 if i % 2 else 3.5, fell_of(i)))
    store.close()
    return out


def test_compare_two_runs_of_one_campaign(tmp_path):
    from orchestrator.report.compare import CompareError, compare_campaigns, format_comparison

    first = _store(tmp_path / "a", lambda i: i % 4 == 0)  # 10 of 40 fall, all at 3.5 N·s
    second = _store(tmp_path / "b", lambda i: i % 4 == 0 or i in (1, 3, 5, 7, 9, 11), backend="attached b")
    c = compare_campaigns(first, second)
    m = c["modes"]["analytic"]
    assert (m["first"]["falls"], m["second"]["falls"], m["first"]["pushes"]) == (10, 16, 40)
    assert m["first"]["ci95"] == pytest.approx(list(wilson_interval(10, 40)))
    assert m["intervals_overlap"] is True
    assert (m["paired"]["only_first_fell"], m["paired"]["only_second_fell"]) == (0, 6)
    assert m["paired"]["mcnemar_p"] == pytest.approx(2 / 2 ** 6)
    assert m["per_impulse"]["1.5"]["second"]["falls"] == 6 and m["per_impulse"]["3.5"]["first"]["falls"] == 10
    assert m["per_impulse"]["1.5"]["first"]["falls"] == 0
    text = format_comparison(c)
    assert "| analytic | all | 10/40 = 25% [" in text and "attached b" in text
    never = _store(tmp_path / "c", lambda i: False)
    always = _store(tmp_path / "d", lambda i: True)
    assert compare_campaigns(never, always)["modes"]["analytic"]["intervals_overlap"] is False
    other = _store(tmp_path / "e", lambda i: False, file_hash="ef" * 32)
    with pytest.raises(CompareError, match="different campaigns"):
        compare_campaigns(first, other)


def test_a_j50_beyond_the_tested_range_is_a_bound_in_the_figure_and_the_report(tmp_path):
    """quick.toml's old range (0.25-4 N·s) left analytic's J50 far outside it: its extrapolated interval was
    drawn and the x axis ran from -40 to 60 N·s. Now the axis spans the tested impulses and the J50 is a bound."""
    from matplotlib.lines import Line2D

    from orchestrator.report import figures

    rng = np.random.default_rng(5)
    j = rng.uniform(0.25, 4.0, 60)
    modes = {"open_loop": j > 1.4, "analytic": rng.random(60) < 0.25 * j / 4.0}  # analytic: 6 falls, rare
    fits = {m: fit_logistic(j, fell) for m, fell in modes.items()}
    assert fits["analytic"].note == "extrapolated" and fits["analytic"].j50 > 4.0
    assert fits["analytic"].label() == f"> {j.max():.2f} N·s (beyond the tested range)"
    curves = {m: fall_curve(j, fell, choose_bins(j)) for m, fell in modes.items()}
    fig = figures.fall_probability(tmp_path / "f.png", "t", curves, fits, figures.mode_colours(list(modes)))
    ax = fig.axes[0]
    lo, hi = ax.get_xlim()
    margin = 0.1 * (j.max() - j.min())
    assert j.min() - margin <= lo < j.min() and j.max() < hi <= j.max() + margin, (lo, hi)
    xs = np.concatenate([np.asarray(line.get_xdata(), float) for line in ax.get_lines()
                         if isinstance(line, Line2D) and line.get_transform() == ax.transData])  # not axhline
    assert np.all((xs >= lo) & (xs <= hi)), "something is drawn outside the tested range"
    diamonds = [line for line in ax.get_lines() if line.get_marker() == "D"]
    assert len(diamonds) == 1  # open loop's J50 only; analytic's is an arrow at the range's edge
    assert [t.get_text() for t in ax.get_legend().get_texts()][1] == f"analytic: J50 {fits['analytic'].label()}"


def test_a_push_in_the_trial_of_the_previous_one_followed_a_survived_push():
    from orchestrator.report.data import _follows_survived

    # (repeat, push_index, ..., trial_id), stored out of push order: repeat 1 ran first
    rows = [(1, 0, 2.0, 11), (1, 1, 2.0, 11), (0, 0, 2.0, 5), (0, 1, 2.0, 5), (0, 2, 2.0, 6), (0, 3, 2.0, 6)]
    assert _follows_survived(rows).tolist() == [False, True, False, True, False, True]


def test_a_single_impulse_figure_has_a_readable_axis(tmp_path):
    """Fig. 5 and 6 push with one impulse: the axis is that impulse +-0.5 N·s (it was +-6e-5 N·s with an offset
    label), and the modes' points sit apart at it."""
    from orchestrator.report import figures

    j = np.full(40, 2.0)
    modes = {"analytic": np.arange(40) < 2, "learned": np.arange(40) < 3}
    fits = {m: fit_logistic(j, fell) for m, fell in modes.items()}
    curves = {m: fall_curve(j, fell, choose_bins(j)) for m, fell in modes.items()}
    fig = figures.fall_probability(tmp_path / "f.png", "t", curves, fits, figures.mode_colours(list(modes)))
    ax = fig.axes[0]
    assert ax.get_xlim() == pytest.approx((1.5, 2.5))
    fig.canvas.draw()
    assert ax.xaxis.get_major_formatter().get_offset() == ""
    xs = sorted(float(line.get_xdata()[0]) for line in ax.get_lines() if line.get_marker() == "o")
    assert len(xs) == 2 and 0.005 < xs[1] - xs[0] < 0.1


def test_j50_by_where_in_the_step_the_push_came(tmp_path):
    """Pushes in the first half of the step fall from 1 N·s, in the second from 3 N·s (the CPG phase spans two
    steps, pi each): the report's quarters find each law, and pushes with no phase are left out."""
    store = ResultStore(tmp_path)
    rng = np.random.default_rng(7)
    j = rng.uniform(0.0, 4.0, 800)
    phase = rng.uniform(0.0, 2 * np.pi, 800)
    j50 = np.where(np.mod(phase, np.pi) < 0.5 * np.pi, 1.0, 3.0)
    fell = rng.random(800) < 1 / (1 + np.exp(-SLOPE * (j - j50)))
    for i, (ji, fi, ph) in enumerate(zip(j, fell, phase)):
        store.write_push(dataclasses.replace(_push("analytic", i, ji, bool(fi)), phase=float(ph)))
    store.write_push(dataclasses.replace(_push("analytic", 800, 0.1, True), phase=None))  # counted above only
    store.close()
    summary = write_report(tmp_path)
    bins = summary["analytic"]["by_step_phase"]
    assert [(b["from"], b["to"]) for b in bins] == [(0.0, 0.25), (0.25, 0.5), (0.5, 0.75), (0.75, 1.0)]
    assert sum(b["pushes"] for b in bins) == 800 and summary["analytic"]["pushes"] == 801
    for b, truth in zip(bins, (1.0, 1.0, 3.0, 3.0)):
        assert b["j50_ci"][0] < truth < b["j50_ci"][1] and abs(b["j50"] - truth) < 0.3
    text = Path(summary["report"]).read_text()
    assert "## By where in the step the push came" in text and "| 0%–25% | 25%–50% |" in text
    assert bins[0]["j50_label"] in text


@pytest.mark.parametrize("case", ["no phase", "one impulse"])
def test_no_phase_section_without_phases_or_without_a_curve(tmp_path, case):
    store = ResultStore(tmp_path)
    for i, ji in enumerate(np.linspace(0.0, 2.0, 20)):
        push = _push("analytic", i, 2.0 if case == "one impulse" else ji, bool(ji > 1.0))
        store.write_push(dataclasses.replace(push, phase=None if case == "no phase" else 0.3 * i))
    store.close()
    summary = write_report(tmp_path)
    assert summary["analytic"]["falls"] == 10 and "by_step_phase" not in summary["analytic"]
    assert "By where in the step" not in Path(summary["report"]).read_text()


def test_the_return_step_is_where_a_push_is_back_inside_the_walks_own_noise():
    errors = ([0.0, 0.0], [0.05, 0.01, 0.0], [0.05, 0.0, -0.03], [0.03, 0.0, 0.01, 0.0])
    assert [return_step(np.array(e), 0.02) for e in errors] == [1, 2, 4, 2]
    rng = np.random.default_rng(3)

    def push(capture_steps: int) -> np.ndarray:  # capture steps of 5 cm, then the walk's noise (|e| < 1 cm)
        e = np.r_[np.full(capture_steps, 0.05), rng.uniform(-0.01, 0.01, 9 - capture_steps)]
        return np.c_[e, np.zeros(9)]

    first = {(0, i): push(3) for i in range(40)}
    second = {(0, i): push(2) for i in range(40)}
    second[(0, 0)] = push(2)[:8]  # fewer than 9 steps: not compared
    back = paired_return(first, second)
    assert back.pushes == 39 and 0.0095 < back.band < 0.01  # the 99 % quantile of the first mode's noise
    assert 5.0 > back.first >= 3.0 and back.first - 0.5 > back.second >= 2.0
    assert back.sooner_second > 30 > 5 > back.sooner_first
    assert back.ci[0] < back.difference < back.ci[1] < 0.0 and back.p_value < 1e-4
