"""Campaign files, and campaigns end to end through real processes (orchestrator, router, services)."""

from __future__ import annotations

import json
import os
import re
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import msgspec
import pytest

from orchestrator import campaign as cf
from orchestrator.stack import process_exited
from services.learning.store import ModelStore

def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "c.toml"
    p.write_text(text)
    return p


# edits of the tiny campaign (conftest.campaign_toml, 2 pushes) that make it malformed, and the key they name
MALFORMED = [
    (lambda t: t.replace("seed = 3", 'seed = "x"'), "seed"),  # wrong type
    (lambda t: t + "colour = 1\n", "colour"),  # unknown key
    (lambda t: t.replace("[0.5, 5.0]", "[-0.5, 5.0]"), "push.impulse.values"),  # negative impulse
    (lambda t: t.replace('modes = ["open_loop"]\n', ""), "modes"),  # missing mode
    (lambda t: t.replace('["open_loop"]', '["walking"]'), "modes"),  # unknown mode
    (lambda t: t.replace("settle = 2.0", "settle = 1.0"), "push.settle"),  # outcome window overlap
    (lambda t: t.replace("window = 1.5", "window = "), "syntax"),  # not TOML
    (lambda t: t + '[params.learner]\ntheta_source = "imu"\n', "params.learner.theta_source"),  # unknown source
    (lambda t: t + '[params.learner.gradient]\nquiet = 0.1\n', "params.learner.gradient"),  # unknown field
    (lambda t: t + '[params.cpg]\nstep_freq = "fast"\n', "params.cpg.step_freq"),  # wrong type
    (lambda t: t + '[params.sim]\nlatency_ticks = -1\n', "params.sim.latency_ticks"),  # out of range
    (lambda t: t + '[learning]\neta = 0.2\n', "learning"),  # the old table is unknown
]


@pytest.mark.parametrize("edit, key", MALFORMED, ids=[f"{i}-{key}" for i, (_, key) in enumerate(MALFORMED)])
def test_malformed_campaign_names_file_key_reason(tmp_path, tiny_campaign, edit, key):
    text = tiny_campaign.text(push={"count": 2})
    assert edit(text) != text  # the edit applies to this text
    path = write(tmp_path, edit(text))
    with pytest.raises(cf.CampaignError) as err:
        cf.load(path)
    message = str(err.value)
    assert "\n" not in message and message.startswith(str(path)) and key in message


def test_malformed_campaign_exits_2_with_one_line_and_starts_nothing(tmp_path, tiny_campaign):
    path = write(tmp_path, tiny_campaign.text(push={"count": 2}).replace("[0.5, 5.0]", "[-0.5, 5.0]"))
    out = tmp_path / "out"
    proc = campaign_cli("run", str(path), "--out", str(out), timeout=60)
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1 and "push.impulse.values" in proc.stderr
    assert not out.exists()


def test_params_tables_reach_every_service_through_biped_params(tmp_path, tiny_campaign):
    """A campaign's [params.*] tables are the services' parameters: each service's section of BIPED_PARAMS
    (what ServiceBackend and `biped trial` hand the stack) decodes to the file's values, the rest defaults."""
    from orchestrator.params import StackParams, service_env
    from plant.sim.config import SimConfig
    from services.analytic.capture_step import CaptureStepParams
    from services.estimation.estimator import EstimatorParams
    from services.learning.learner import LearnerParams
    from services.motion.cpg import CPGParams
    from services.runtime.params import section_from_env

    text = (tiny_campaign.text(push={"count": 2})
            + '[params.learner]\neta = 0.2\ndimensions = ["sagittal"]\ntheta_source = "trunk"\n'
            'use_phase = true\ninit_D = 3.0\n[params.learner.gradient]\nlean_deadband = 0.03\n'
            '[params.cpg]\ncarry_urgency = true\n[params.sim]\nlatency_ticks = 2\n'
            '[params.capture_step]\nsagittal_gain = 0.6\n[params.estimator]\nattitude_source = "accelerometer"\n')
    c = cf.load(write(tmp_path, text))[0]
    env = service_env(c.params)
    sections = {"sim": SimConfig, "cpg": CPGParams, "capture_step": CaptureStepParams, "estimator": EstimatorParams,
                "learner": LearnerParams}
    assert set(sections) == set(StackParams.__struct_fields__)
    got = {name: section_from_env(name, cls, env) for name, cls in sections.items()}
    assert got == {name: getattr(c.params, name) for name in sections}
    p = got["learner"]
    assert (p.eta, p.dimensions, p.theta_source, p.use_phase, p.init_D) == (0.2, ("sagittal",), "trunk", True, 3.0)
    assert (p.gradient.lean_deadband, p.gradient.quiet_band) == (0.03, LearnerParams().gradient.quiet_band)
    assert (got["cpg"].carry_urgency, got["sim"].latency_ticks, got["capture_step"].sagittal_gain,
            got["estimator"].attitude_source) == (True, 2, 0.6, "accelerometer")
    assert cf.load(tiny_campaign(push={"count": 2}))[0].params == StackParams()


@pytest.mark.parametrize("path", sorted((Path(__file__).parents[1] / "campaigns").glob("*.toml")), ids=lambda p: p.name)
def test_the_shipped_campaign_files_are_valid(path):
    c, _ = cf.load(path)
    assert len(cf.plan(c)) == len(c.modes) * c.repeats * c.push.count


def test_plan_is_paired_across_modes_and_reproducible(tiny_campaign):
    c, digest = cf.load(tiny_campaign(modes=["open_loop", "analytic"], push={"count": 6}))
    plan = cf.plan(c)
    by_mode = {m: [(p.impulse, p.delay) for p in plan if p.mode == m] for m in c.modes}
    assert by_mode["open_loop"] == by_mode["analytic"] and len(plan) == 12
    assert plan == cf.plan(c) and len(digest) == 64


# ------------------------------------------------------------------ end to end
def campaign_env(private_config, tmp_path):
    config = private_config("unused")
    return {**os.environ, "BIPED_ZENOH_CONNECT": config.endpoints[0], "BIPED_RUN_DIR": str(tmp_path / "run")}


def campaign_cli(*args: str, timeout: float = 120, **kw) -> subprocess.CompletedProcess:
    """``biped campaign *args`` in a process, its output captured."""
    return subprocess.run([sys.executable, "-m", "orchestrator.cli", "campaign", *args], capture_output=True,
                          text=True, timeout=timeout, **kw)


def run_on_both_backends(path: Path, private_config, tmp_path: Path):
    """Run campaign ``path`` on the service processes, then in process; yield (backend, out folder, stdout) after
    each run succeeded."""
    for run, extra in (("services", ()), ("inproc", ("--in-process",))):
        out = tmp_path / run
        done = campaign_cli("run", str(path), "--out", str(out), *extra, timeout=300,
                            env=campaign_env(private_config, tmp_path / run))
        assert done.returncode == 0, done.stdout + done.stderr
        yield run, out, done.stdout


def start_campaign(path: Path, out: Path, env: dict, *extra: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "orchestrator.cli", "campaign", "run", str(path), "--out", str(out),
                             *extra], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)


def rows(out: Path) -> list[tuple]:
    db = out / "results.sqlite"
    if not db.exists():
        return []
    con = sqlite3.connect(db, timeout=5)
    try:
        return con.execute("SELECT mode, push_index, valid, fell FROM pushes ORDER BY push_index").fetchall()
    except sqlite3.OperationalError:
        return []
    finally:
        con.close()


def wait_rows(out: Path, n: int, proc: subprocess.Popen, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while len(rows(out)) < n:
        assert proc.poll() is None, proc.stdout.read()
        assert time.monotonic() < deadline, "campaign made no progress"
        time.sleep(0.2)


def kill_tree_leftovers(out: Path) -> None:
    for pid_file in (out / "logs").rglob("*.pid"):
        try:
            os.kill(int(pid_file.read_text()), signal.SIGKILL)
        except (ProcessLookupError, ValueError):
            pass


@pytest.mark.integration
def test_small_campaign_end_to_end_writes_database_and_figure(tmp_path, private_config, tiny_campaign):
    out = tmp_path / "out"
    proc = start_campaign(tiny_campaign(push={"count": 4}), out, campaign_env(private_config, tmp_path))
    text, _ = proc.communicate(timeout=240)
    assert proc.returncode == 0, text
    got = rows(out)
    assert [r[1] for r in got] == [0, 1, 2, 3] and all(r[2] == 1 for r in got)
    assert [r[3] for r in got] == [0, 1, 0, 1]  # 0.5 N s is survived, 5 N s is not, open loop
    assert (out / "fig4_fall_probability.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out / "report.md").read_text().count("open_loop") >= 1


@pytest.mark.integration
def test_sigkill_orchestrator_then_resume_stores_every_push_once(tmp_path, private_config, tiny_campaign):
    out, env = tmp_path / "out", campaign_env(private_config, tmp_path)
    path = tiny_campaign(push={"count": 6})
    proc = start_campaign(path, out, env)
    try:
        wait_rows(out, 2, proc, timeout=180)
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        assert 2 <= len(rows(out)) < 6
        again = start_campaign(path, out, env, "--resume")
        text, _ = again.communicate(timeout=240)
        assert again.returncode == 0, text
        assert [r[1] for r in rows(out)] == list(range(6))
    finally:
        kill_tree_leftovers(out)


@pytest.mark.integration
def test_a_resumed_campaign_replaces_the_killed_orchestrators_router(tmp_path, private_config, tiny_campaign):
    """The killed orchestrator's router still listens when the resume starts (here: stopped, so that its leash
    cannot end it first); the resumed campaign stops it and runs on its own router."""
    out, env = tmp_path / "out", campaign_env(private_config, tmp_path)
    path = tiny_campaign(push={"count": 3})
    proc = start_campaign(path, out, env)
    try:
        wait_rows(out, 1, proc, timeout=180)
        old_router = int((out / "logs" / "router.pid").read_text())
        os.kill(old_router, signal.SIGSTOP)
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        again = start_campaign(path, out, env, "--resume")
        text, _ = again.communicate(timeout=240)
        assert again.returncode == 0, text
        assert [r[1] for r in rows(out)] == list(range(3))
        assert process_exited(old_router), f"the old router {old_router} still runs"
    finally:
        kill_tree_leftovers(out)


@pytest.mark.integration
def test_the_in_process_workers_exit_with_a_killed_orchestrator(tmp_path, private_config, tiny_campaign):
    out, env = tmp_path / "out", campaign_env(private_config, tmp_path)
    proc = start_campaign(tiny_campaign(workers=2, push={"count": 40}), out, env, "--in-process")
    workers: list[int] = []
    try:
        wait_rows(out, 1, proc, timeout=180)
        workers = [int(p) for p in subprocess.run(["pgrep", "-P", str(proc.pid)], capture_output=True,
                                                  text=True).stdout.split()]
        assert workers, "no worker process found"
        os.kill(proc.pid, signal.SIGKILL)  # the orchestrator alone: SIGKILL runs no clean-up
        proc.wait(timeout=10)
        deadline = time.monotonic() + 10
        while not all(process_exited(w) for w in workers) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert all(process_exited(w) for w in workers), "a worker outlived its orchestrator"
        assert len(rows(out)) < 40
    finally:
        for w in workers:
            try:
                os.kill(w, signal.SIGKILL)
            except ProcessLookupError:
                pass


@pytest.mark.integration
def test_sigkill_a_service_marks_the_push_invalid_and_the_campaign_completes(tmp_path, private_config, tiny_campaign):
    out, env = tmp_path / "out", campaign_env(private_config, tmp_path)
    proc = start_campaign(tiny_campaign(push={"count": 5}), out, env)
    try:
        wait_rows(out, 1, proc, timeout=180)
        os.kill(int((out / "logs" / "t-w0" / "motion.pid").read_text()), signal.SIGKILL)
        text, _ = proc.communicate(timeout=240)
        assert proc.returncode == 0, text
        got = rows(out)
        assert [r[1] for r in got] == list(range(5))
        assert sum(1 for r in got if r[2] == 0) == 1  # exactly the push in flight
    finally:
        kill_tree_leftovers(out)


#: one learning run (learned_only from zero) of 0.5 N s pushes
LEARNING = {"name": "tl", "modes": ["learned_only"], "seed": 2, "push": {"count": 5, "impulse": {"values": [0.5]}},
            "params": {"learner": {"eta": 0.3}}}


@pytest.mark.integration
def test_sigkill_learning_service_restarts_with_its_saved_model(tmp_path, private_config, tiny_campaign):
    out, env = tmp_path / "out", campaign_env(private_config, tmp_path)
    proc = start_campaign(tiny_campaign(**LEARNING), out, env)
    try:
        current = out / "models" / "learned_only-r0" / "tl-w0" / "current"
        wait_rows(out, 2, proc, timeout=180)
        deadline = time.monotonic() + 60
        while not current.exists():  # the update worker has saved at least one version
            assert time.monotonic() < deadline and proc.poll() is None
            time.sleep(0.2)
        os.kill(int((out / "logs" / "tl-w0" / "learning.pid").read_text()), signal.SIGKILL)
        text, _ = proc.communicate(timeout=240)
        assert proc.returncode == 0, text
        assert [r[1] for r in rows(out)] == list(range(5))
        log = (out / "logs" / "tl-w0" / "learning.log").read_text()
        assert re.search(r"loaded \S+/v\d{8} \(([1-9]\d*) updates\)", log), log[-2000:]
    finally:
        kill_tree_leftovers(out)


REPRODUCIBLE = {"name": "tr", "modes": ["open_loop", "learned_only"], "seed": 3, "repeats": 2, "workers": 2,
                "push": {"count": 3, "impulse": {"values": [2.5, 0.8, 2.0]}, "jitter": 0.9},
                "params": {"learner": {"eta": 0.5}}}


@pytest.mark.integration
def test_a_campaign_rerun_measures_the_same_pushes(tmp_path, private_config, tiny_campaign):
    """Lockstep trials seeded by their block (not by which worker ran them when), learning swapped at fixed
    ticks: a run of a campaign file on the service processes with two workers stores the same outcomes, push
    for push, as the in-process backend (--in-process: each worker a process running the chain in one thread,
    no bus, no timing), the reference any re-run is held to."""
    outcomes, records = {}, {}
    path = tiny_campaign(**REPRODUCIBLE)
    for run, extra in (("a", ()), ("inproc", ("--in-process",))):
        out, env = tmp_path / run, campaign_env(private_config, tmp_path / run)
        env["BIPED_PARAMS"] = '{"cpg": {"step_freq": 3.0}}'  # the campaign hands its own tree: this one is unseen
        proc = start_campaign(path, out, env, *extra)  # the file's two workers
        try:
            text, _ = proc.communicate(timeout=400)
            assert proc.returncode == 0, text
        finally:
            kill_tree_leftovers(out)
        con = sqlite3.connect(out / "results.sqlite")
        outcomes[run] = con.execute("SELECT mode, repeat, push_index, valid, fell, time_to_fall, max_tilt, step_sizes, "
                                    "recovery_steps, phase FROM pushes ORDER BY mode, repeat, push_index"
                                    ).fetchall()
        records[run] = con.execute("SELECT params, backend FROM campaign").fetchone()
        con.close()
    assert len(outcomes["a"]) == 12 and all(r[3] == 1 for r in outcomes["a"])
    assert 0 < sum(r[4] for r in outcomes["a"]) < 12  # some pushes fell, some did not
    assert outcomes["a"] == outcomes["inproc"]
    from orchestrator.params import StackParams, resolve, to_builtins

    stored = json.loads(records["a"][0])
    assert records["a"][1] == "services" and records["inproc"][1] == "in-process"
    assert stored == json.loads(records["inproc"][0]) == to_builtins(resolve({"learner": {"eta": 0.5}}))
    assert stored["cpg"] == to_builtins(StackParams().cpg)


def test_the_worker_count_runs_the_same_trials(tmp_path, tiny_campaign):
    """The file's ``workers`` splits an analytic mode's pushes into blocks, and so into trials; ``--workers``
    only says how many processes run the blocks: one or two measure the same pushes in the same trials (the
    ticks are each process's clock)."""
    path = tiny_campaign(name="tw", modes=["analytic"], seed=5, workers=2,
                         push={"count": 4, "impulse": {"values": [0.5, 1.0]}})
    outcomes = []
    for n in (1, 2):
        out = tmp_path / f"w{n}"
        run = subprocess.run([sys.executable, "-m", "orchestrator.cli", "campaign", "run", str(path), "--out", str(out),
                              "--in-process", "--workers", str(n)], capture_output=True, text=True, timeout=300)
        assert run.returncode == 0, run.stdout + run.stderr
        assert f"{n} workers" in run.stdout
        con = sqlite3.connect(out / "results.sqlite")
        outcomes.append(con.execute("SELECT push_index, valid, fell, phase, max_tilt, step_sizes, trials.seed "
                                    "FROM pushes JOIN trials ON trials.id = trial_id ORDER BY push_index").fetchall())
        con.close()
    assert len(outcomes[0]) == 4 and all(row[1] == 1 for row in outcomes[0])
    assert outcomes[0] == outcomes[1]


def test_a_resumed_block_is_replayed_in_the_trials_of_an_uninterrupted_run(tmp_path, tiny_campaign):
    """An analytic block cut short (push 5 of block 1 = pushes 1, 3, 5 never stored) cannot go on in its
    trial: the resume moves the block's stored pushes to discarded_pushes and replays it from its first push,
    storing what the uninterrupted run stored, trial seeds, ticks and phases included; block 0 is kept."""
    path = tiny_campaign(name="tb", modes=["analytic"], seed=5, workers=2,
                         push={"count": 6, "impulse": {"values": [0.5, 1.0]}})
    out = tmp_path / "out"
    cli = [sys.executable, "-m", "orchestrator.cli", "campaign", "run", str(path), "--out", str(out), "--in-process"]
    outcome = ("SELECT push_index, valid, fell, at_tick, phase, max_tilt, step_sizes, trials.seed "
               "FROM pushes JOIN trials ON trials.id = trial_id ORDER BY push_index")
    first = subprocess.run(cli, capture_output=True, text=True, timeout=300)
    assert first.returncode == 0, first.stdout + first.stderr
    con = sqlite3.connect(out / "results.sqlite")
    uninterrupted = con.execute(outcome).fetchall()
    assert [row[:3] for row in uninterrupted] == [(i, 1, 0) for i in range(6)]  # survived: one trial per block
    con.execute("DELETE FROM pushes WHERE push_index = 5")  # as if killed before the block's last push
    con.commit()
    con.close()
    again = subprocess.run([*cli, "--resume"], capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stdout + again.stderr
    assert [line for line in again.stdout.splitlines() if line.startswith("discarded ")] == [
        "discarded analytic/r0: 2 stored pushes moved to discarded_pushes, block 1 of 2 cut short "
        "(2 of 3 pushes valid, 0 invalid): it re-runs from its first push"]
    con = sqlite3.connect(out / "results.sqlite")
    assert con.execute(outcome).fetchall() == uninterrupted
    assert con.execute("SELECT push_index FROM discarded_pushes ORDER BY 1").fetchall() == [(1,), (3,)]
    con.close()


def test_in_process_resume_replays_a_learning_run_cut_short(tmp_path, tiny_campaign):
    """A learning run interrupted in the middle cannot go on learning identically: the resume discards its
    stored pushes (one line, moved to discarded_pushes) and replays it from its first push, storing the same
    outcomes as the uninterrupted run; each run leaves its learner in <out>/models/<mode>-r<repeat>."""
    path, out = tiny_campaign(**{**LEARNING, "push": {**LEARNING["push"], "count": 2}}), tmp_path / "out"
    cli = [sys.executable, "-m", "orchestrator.cli", "campaign", "run", str(path), "--out", str(out), "--in-process"]
    first = subprocess.run(cli, capture_output=True, text=True, timeout=300)
    assert first.returncode == 0, first.stdout + first.stderr
    outcome = ("SELECT mode, repeat, push_index, valid, fell, time_to_fall, max_tilt, step_sizes, at_tick, phase "
               "FROM pushes ORDER BY push_index")
    con = sqlite3.connect(out / "results.sqlite")
    assert con.execute("SELECT count(*), max(valid) FROM pushes").fetchone() == (2, 1)
    uninterrupted = con.execute(outcome).fetchall()
    saved = out / "models" / "learned_only-r0"  # the learner as the run left it, where the services keep theirs
    meta, _ = ModelStore(saved).load()
    assert meta["n_updates"] > 0 and meta["params"]["eta"] == 0.3
    first_saved = (saved / "current" / "learner.json").stat().st_mtime_ns
    con.execute("DELETE FROM pushes WHERE push_index = 1")  # as if killed after the first push
    con.commit()
    con.close()
    again = subprocess.run([*cli, "--resume"], capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stdout + again.stderr
    discarded = [line for line in again.stdout.splitlines() if line.startswith("discarded ")]
    assert len(discarded) == 1 and "learned_only/r0: 1 stored pushes" in discarded[0]
    assert "learning run cut short" in discarded[0]
    con = sqlite3.connect(out / "results.sqlite")
    assert con.execute(outcome).fetchall() == uninterrupted
    assert con.execute("SELECT push_index, discard_reason LIKE 'learning run cut short%' FROM discarded_pushes"
                       ).fetchall() == [(0, 1)]
    con.close()
    replayed, _ = ModelStore(saved).load()  # the replay started from zero and saved the same learner again
    assert (saved / "current" / "learner.json").stat().st_mtime_ns > first_saved
    assert {k: replayed[k] for k in ("n_updates", "n_steps", "xi_ref")} == {k: meta[k] for k in ("n_updates", "n_steps", "xi_ref")}


EXPLORING = {**LEARNING, "push": {**LEARNING["push"], "count": 2},
             "explore": {"duration": 12.0, "trial": 8.0, "learn_from_pushes": False},
             "params": {"learner": {"eta": 0.3, "explore": {"step": 0.05, "time": 0.04, "every": 3, "start": 4}}}}


def test_a_learning_run_explores_first_then_meets_its_pushes_frozen(tmp_path, tiny_campaign):
    """[explore]: the learning run walks 12 s without pushes (trials of 8 s, learning, its learner disturbing
    its own steps), then its pushes come with the learner frozen: it learns nothing more from them."""
    from orchestrator import protocol
    from orchestrator.inproc import InProcessBackend
    from orchestrator.results import ResultStore

    c, _ = cf.load(tiny_campaign(**EXPLORING))
    backend, store = InProcessBackend(c), ResultStore(tmp_path / "out")
    starts = []  # (learning, the learner's updates) at the start of every trial
    new_trial = backend.new_trial

    def counting(mode, step_size, seed, learning=True):
        starts.append((learning, backend.stack.learner.n_updates))
        return new_trial(mode, step_size, seed, learning)

    backend.new_trial = counting
    [block] = protocol.blocks(cf.plan(c), 1)
    protocol.run_block(c, block, backend, store)
    explored = [learning for learning, _ in starts].index(False)
    assert explored == 2 and all(learning for learning, _ in starts[:explored])  # 8 s + 4 s, then the pushes
    learned = starts[explored][1]
    assert learned > 0 and backend.stack.learning_node.explored_steps >= 2
    assert all(n == learned for _, n in starts[explored:]) and backend.stack.learner.n_updates == learned
    store.close()


TRAINING = {**LEARNING, "push": {**LEARNING["push"], "count": 2}, "train": {"pushes": 3},
            "explore": {"learn_from_pushes": False}}


def test_a_learning_run_trains_first_then_meets_its_pushes_frozen(tmp_path, tiny_campaign):
    """[train]: the learning run learns from 3 training pushes (own draws and trial seeds, stored apart), then
    its measured pushes come with the learner frozen; the report says so."""
    from orchestrator import protocol
    from orchestrator.inproc import InProcessBackend
    from orchestrator.report import write_report
    from orchestrator.results import ResultStore

    c, _ = cf.load(tiny_campaign(**TRAINING))
    assert cf.plan_training(c, "learned_only", 0) == cf.plan_training(c, "learned_only", 0)
    assert [p.delay for p in cf.plan_training(c, "learned_only", 0)] != [p.delay for p in cf.plan(c)][:3]
    backend, store = InProcessBackend(c), ResultStore(tmp_path)
    store.write_campaign(c.name, "c.toml", "-", "test", msgspec.to_builtins(c), {}, "in-process")
    starts = []  # (seed, learning, the learner's updates) at the start of every trial
    new_trial = backend.new_trial

    def counting(mode, step_size, seed, learning=True):
        starts.append((seed, learning, backend.stack.learner.n_updates))
        return new_trial(mode, step_size, seed, learning)

    backend.new_trial = counting
    [block] = protocol.blocks(cf.plan(c), 1)
    protocol.run_block(c, block, backend, store)
    store.close()
    con = sqlite3.connect(tmp_path / "results.sqlite")
    trained = con.execute("SELECT push_index, valid, fell, discarded FROM training_pushes ORDER BY id").fetchall()
    measured = con.execute("SELECT push_index, valid FROM pushes ORDER BY id").fetchall()
    con.close()
    assert trained == [(0, 1, 0, None), (1, 1, 0, None), (2, 1, 0, None)] and measured == [(0, 1), (1, 1)]
    assert [learning for _, learning, _ in starts] == [True, False]  # 0.5 N s: one trial each, all survived
    assert starts[0][0] == protocol.train_seed(c, 0, 0) != protocol.trial_seed(c, 0, 0, 0) == starts[1][0]
    learned = starts[1][2]
    assert learned > starts[0][2] == 0 and backend.stack.learner.n_updates == learned
    write_report(tmp_path)
    report = (tmp_path / "report.md").read_text()
    assert "## Training pushes before the measured ones" in report and "frozen" in report
    assert "| learned_only | 1 | 3 | 0 | 0 | 0.0% (0 of 1) | 0.0% (0 of 1) |" in report


@pytest.mark.integration
def test_a_training_campaign_stores_the_same_training_on_both_backends(tmp_path, private_config, tiny_campaign):
    """The services and the in-process chain train alike: the same training pushes, then the same measured ones."""
    stored = {}
    for run, out, stdout in run_on_both_backends(tiny_campaign(**TRAINING), private_config, tmp_path):
        assert "1 learning runs learn from 3 training pushes first" in stdout
        con = sqlite3.connect(out / "results.sqlite")
        # at_tick counts from the plant's start, which the services reach after a start-up of their own:
        # compared as ticks since the first push of the table (each table's pushes are one trial here)
        stored[run] = [[(i, imp, tick - rows[0][2], *rest) for i, imp, tick, *rest in rows] for rows in (
            con.execute(f"SELECT push_index, impulse, at_tick, valid, fell, max_tilt, step_sizes FROM {t} "
                        "ORDER BY id").fetchall() for t in ("training_pushes", "pushes"))]
        trials = [con.execute(f"SELECT COUNT(DISTINCT trial_id) FROM {t}").fetchone()[0]
                  for t in ("training_pushes", "pushes")]
        con.close()
        assert [len(rows) for rows in stored[run]] == [3, 2] and trials == [1, 1]
    assert stored["services"] == stored["inproc"]


@pytest.mark.parametrize("edit, reason", [
    ({"modes": ["open_loop"], "train": {"pushes": 3}}, "train.pushes: trains a learner, but none"),
    ({"push": {"count": 100_000}, "train": {"pushes": 100_001}}, "push.count: (modes x count + learning modes"),
])
def test_training_without_a_learner_or_beyond_the_plan_limit_is_refused(tiny_campaign, edit, reason):
    with pytest.raises(cf.CampaignError, match=re.escape(reason)):
        cf.load(tiny_campaign(**{**LEARNING, **edit}))


def test_the_cli_names_the_training_and_refuses_to_record_it(tmp_path, tiny_campaign):
    """validate counts the training pushes; --record with [train] is one line, exit 2, nothing run."""
    path = tiny_campaign(**TRAINING)
    validate = campaign_cli("validate", str(path))
    assert validate.returncode == 0 and "1 modes x 2 pushes, 3 training pushes per learning run" in validate.stdout
    record = campaign_cli("run", str(path), "--out", str(tmp_path / "out"), "--record", "0")
    assert record.returncode == 2 and record.stderr.strip().splitlines() == [
        "biped campaign: --record: not with [train] pushes (a training push and a measured push share their "
        "numbers)"]
    assert not (tmp_path / "out").exists()


@pytest.mark.integration
def test_an_exploring_campaign_stores_its_exploration_and_reports_it(tmp_path, private_config, tiny_campaign):
    """The services and the in-process chain explore alike: the same exploration trials, the same pushes."""
    stored = {}
    for run, out, stdout in run_on_both_backends(tiny_campaign(**EXPLORING), private_config, tmp_path):
        assert "1 learning runs explore 12 s first" in stdout
        con = sqlite3.connect(out / "results.sqlite")
        trials = con.execute("SELECT mode, repeat, walked, fell, discarded FROM explorations ORDER BY id").fetchall()
        pushes = con.execute("SELECT push_index, valid, fell, time_to_fall, max_tilt, step_sizes FROM pushes "
                             "ORDER BY push_index").fetchall()
        con.close()
        assert [t[:2] for t in trials] == [("learned_only", 0)] * 2 and all(t[4] is None for t in trials)
        assert sum(t[2] for t in trials) == pytest.approx(12.0, abs=0.02) or any(t[3] for t in trials)
        assert [p[:2] for p in pushes] == [(0, 1), (1, 1)]
        report = (out / "report.md").read_text()
        assert "## Self-exploration before the first push" in report and "frozen" in report
        assert f"| learned_only | 1 | 2 | {sum(t[2] for t in trials) / 60:.1f} | {sum(t[3] for t in trials)} |" in report
        stored[run] = (trials, pushes)
    assert stored["services"] == stored["inproc"]


@pytest.mark.parametrize("edit, reason", [
    ({"modes": ["open_loop"], "explore": {"duration": 10.0}}, "none of ['open_loop'] learns"),
    ({"explore": {"learn_from_pushes": False}}, "needs explore.duration > 0"),
])
def test_an_exploration_without_a_learner_is_refused(tiny_campaign, edit, reason):
    with pytest.raises(cf.CampaignError, match="explore"):
        cf.load(tiny_campaign(**{**LEARNING, **edit}))
    with pytest.raises(cf.CampaignError, match=re.escape(reason)):
        cf.load(tiny_campaign(**{**LEARNING, **edit}))
