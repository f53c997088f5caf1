"""The results store never keeps what did not happen: invalid pushes are re-measured (the old row kept in
invalid_attempts), learning runs cut short are discarded and replayed, database faults are one line on
stderr with exit 2, and campaign files are bounded. No stack is started here: the store API directly, the
CLI in a subprocess up to the point where it would start one, or run_and_report with a fake runner."""

from __future__ import annotations

import json
import os
import shutil
import sqlite3
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import msgspec
import pytest

from orchestrator import campaign as cf
from orchestrator import campaign_cli, protocol
from orchestrator.provenance import environment, environment_label
from orchestrator.results import DB_NAME, PushResult, ResultStore, ResultStoreError

@pytest.fixture
def campaign_text(tiny_campaign):
    """Factory: the text of a campaign file (conftest.campaign_toml) nothing here runs: seed 1, no [walk],
    0.5 and 1 N s pushes."""
    def text(name="st", modes=("open_loop",), repeats=1, count=3, jitter=0.4, workers=1) -> str:
        return tiny_campaign.text(name=name, modes=list(modes), seed=1, repeats=repeats, workers=workers, walk=None,
                                  push={"count": count, "impulse": {"values": [0.5, 1.0]}, "jitter": jitter})

    return text


def push(mode="open_loop", i=0, repeat=0, valid=True, fell=False, reason=None, steps=(), n_sizes=2) -> PushResult:
    return PushResult(mode=mode, push_index=i, trial_id=1, impulse=1.0, direction=(1.0, 0.0), duration=0.1,
                      at_tick=100 + i, phase=0.5 if valid else None, valid=valid, fell=fell,
                      time_to_fall=0.7 if fell else None, max_tilt=0.1 if valid else float("nan"),
                      step_sizes=[[0.05, 0.0]] * n_sizes if valid else [], steps=list(steps), repeat=repeat,
                      reason=reason)


STEP = {"step_index": 1, "t_after_push": 0.4, "size_x": 0.05, "size_y": 0.0, "duration": 0.4, "commanded_x": 0.05,
        "theta_pitch_e": 0.01, "theta_roll_e": 0.0}


def cli(*args: str, cwd: Path | None = None, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "orchestrator.cli", "campaign", *args], capture_output=True,
                          text=True, timeout=120, cwd=cwd, **kw)


def at_once(*calls):
    """Run the thunks ``calls`` (independent CLI calls, each a process) at the same time; their results in
    order."""
    with ThreadPoolExecutor(len(calls)) as pool:
        return [f.result() for f in [pool.submit(call) for call in calls]]


def clis(*calls: tuple[str, ...]) -> list[subprocess.CompletedProcess]:
    """``cli(*args)`` for each ``args`` in ``calls``, at the same time."""
    return at_once(*[lambda args=args: cli(*args) for args in calls])


def one_line_error(proc: subprocess.CompletedProcess) -> str:
    """The single stderr line of a user error (exit 2, no traceback)."""
    assert proc.returncode == 2, proc.stdout + proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert lines[0].startswith("biped campaign: ")
    return lines[0]


# ------------------------------------------------------------------ 1. invalid pushes are re-measured
def test_invalid_push_is_measured_again_and_its_row_kept_in_invalid_attempts(tmp_path):
    store = ResultStore(tmp_path)
    store.write_push(push(i=0))
    store.write_push(push(i=1, valid=False, reason="service motion of st-w0 died"))
    assert store.done() == {("open_loop", 0, 0)}  # the invalid push is still to be measured
    assert store.counts() == (2, 0, 1)
    store.write_push(push(i=1, valid=False, reason="stack st-w0 stalled"))  # invalid again: the newer one stays
    store.write_push(push(i=1, fell=True))  # then measured
    assert store.done() == {("open_loop", 0, 0), ("open_loop", 0, 1)}
    assert store.counts() == (2, 1, 0)
    with pytest.raises(ResultStoreError, match=r"push open_loop/r0/1 is already stored \(valid\)"):
        store.write_push(push(i=1))  # a valid row is never replaced
    store.close()
    con = sqlite3.connect(tmp_path / DB_NAME)
    assert con.execute("SELECT push_index, valid, fell, invalid_reason FROM pushes ORDER BY push_index"
                       ).fetchall() == [(0, 1, 0, None), (1, 1, 1, None)]
    kept = con.execute("SELECT mode, repeat, push_index, valid, invalid_reason, replaced > 0 FROM invalid_attempts "
                       "ORDER BY id").fetchall()
    assert kept == [("open_loop", 0, 1, 0, "service motion of st-w0 died", 1),
                    ("open_loop", 0, 1, 0, "stack st-w0 stalled", 1)]
    con.close()


def test_a_database_of_the_earlier_schema_gets_the_invalid_reason_column(tmp_path):
    con = sqlite3.connect(tmp_path / DB_NAME)
    con.execute("CREATE TABLE pushes (id INTEGER PRIMARY KEY, mode TEXT NOT NULL, repeat INTEGER NOT NULL DEFAULT 0, "
                "push_index INTEGER NOT NULL, trial_id INTEGER, impulse REAL, direction_x REAL, direction_y REAL, "
                "duration REAL, at_tick INTEGER, phase REAL, valid INTEGER, fell INTEGER, time_to_fall REAL, "
                "max_tilt REAL, recovery_steps INTEGER, step_sizes TEXT, wall_time REAL, "
                "UNIQUE (mode, repeat, push_index))")
    con.execute("INSERT INTO pushes (mode, push_index, valid, fell) VALUES ('open_loop', 0, 0, 0)")
    con.commit()
    con.close()
    store = ResultStore(tmp_path, check=True)
    assert store.done() == set()
    store.write_push(push(i=0))
    assert store.done() == {("open_loop", 0, 0)}
    store.close()
    con = sqlite3.connect(tmp_path / DB_NAME)
    assert con.execute("SELECT count(*) FROM invalid_attempts").fetchone() == (1,)
    con.close()



def test_every_trial_records_the_code_version_that_measured_it_and_the_report_names_others(tmp_path):
    from orchestrator.report.data import read_campaign
    from orchestrator.report.markdown import _other_environments, _other_versions

    con = sqlite3.connect(tmp_path / DB_NAME)  # tables of the earlier schema, one old trial
    con.execute("CREATE TABLE trials (id INTEGER PRIMARY KEY, worker INTEGER, robot TEXT, mode TEXT, seed INTEGER, "
                "started REAL, walking_fall INTEGER NOT NULL DEFAULT 0, failure TEXT)")
    con.execute("CREATE TABLE campaign (id INTEGER PRIMARY KEY CHECK (id = 1), name TEXT, file TEXT, file_hash TEXT, "
                "code_version TEXT, spec TEXT, params TEXT, backend TEXT, started REAL)")
    con.execute("INSERT INTO trials (worker, mode) VALUES (0, 'open_loop')")
    con.commit()
    con.close()
    store = ResultStore(tmp_path)
    store.write_campaign("c", "c.toml", "ab" * 32, "v-old", {}, {}, "services")
    store.new_trial(0, "r0", "open_loop", 1)
    store.new_trial(0, "r0", "open_loop", 2)
    store.close()
    con = sqlite3.connect(tmp_path / DB_NAME)  # a --resume in another numerical environment
    con.execute("INSERT INTO trials (worker, mode, environment) VALUES (1, 'open_loop', 'Python 3.12.1 aarch64')")
    con.commit()
    con.close()
    campaign, _ = read_campaign(tmp_path / DB_NAME)
    assert campaign.trial_code_versions == {store.code_version: 2} and store.code_version
    assert _other_versions(campaign) == f" (trials also measured with `{store.code_version}`: 2)"
    label = environment_label(environment())
    assert campaign.environment == label and campaign.trial_environments == {label: 2, "Python 3.12.1 aarch64": 1}
    assert _other_environments(campaign) == " (trials also measured in Python 3.12.1 aarch64: 1)"


def test_the_environment_names_the_numeric_packages_and_numpys_kernels():
    import numpy
    from numpy._core._multiarray_umath import __cpu_dispatch__

    env = environment()
    assert env["packages"]["numpy"] == numpy.__version__ and env["packages"]["dartpy"]
    assert f"numpy {numpy.__version__} (SIMD " in environment_label(env)
    assert set(env["numpy_simd"]) <= set(__cpu_dispatch__)
    # numpy's kernels follow NPY_DISABLE_CPU_FEATURES: with every dispatch target off, only its baseline runs
    code = "import json; from orchestrator.provenance import numpy_simd; print(json.dumps(numpy_simd()))"
    off = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=Path(__file__).parents[1],
                         env={**os.environ, "NPY_DISABLE_CPU_FEATURES": " ".join(__cpu_dispatch__)})
    assert json.loads(off.stdout) == []


# ------------------------------------------------------------------ 2. learning runs replay exactly
def test_discard_run_moves_the_rows_and_their_steps_in_one_transaction(tmp_path):
    store = ResultStore(tmp_path)
    for i in range(3):
        store.write_push(push("learned_only", i, repeat=0, steps=[STEP, {**STEP, "step_index": 2}]))
    store.write_push(push("learned_only", 3, repeat=0, valid=False, reason="stack stalled"))
    store.write_push(push("learned_only", 0, repeat=1, steps=[STEP]))
    assert store.discard_run("learned_only", 0, "learning run cut short") == 4
    assert store.discard_run("learned_only", 5, "nothing stored") == 0
    assert store.done() == {("learned_only", 1, 0)}
    store.close()
    con = sqlite3.connect(tmp_path / DB_NAME)
    rows = con.execute("SELECT push_index, valid, invalid_reason, discard_reason, discarded > ? FROM discarded_pushes "
                       "ORDER BY push_index", (time.time() - 60,)).fetchall()
    assert rows == [(0, 1, None, "learning run cut short", 1), (1, 1, None, "learning run cut short", 1),
                    (2, 1, None, "learning run cut short", 1), (3, 0, "stack stalled", "learning run cut short", 1)]
    assert con.execute("SELECT count(*) FROM steps").fetchone() == (1,)  # the step of r1 stays
    moved = con.execute("SELECT d.push_index, m.step_index FROM moved_steps m JOIN discarded_pushes d "
                        "ON m.from_table = 'discarded_pushes' AND m.from_id = d.id ORDER BY 1, 2").fetchall()
    assert moved == [(0, 1), (0, 2), (1, 1), (1, 2), (2, 1), (2, 2)]
    con.close()


def test_resume_discards_exactly_the_blocks_stored_incomplete(tmp_path, campaign_text):
    c, _ = cf.load(write(tmp_path, campaign_text(modes=("open_loop", "learned_only"), repeats=3)))
    store = ResultStore(tmp_path / "out")
    for i in range(3):
        store.write_push(push("learned_only", i, repeat=0))  # complete: kept
    for i in range(2):
        store.write_push(push("learned_only", i, repeat=1))  # cut short
    for i in range(3):
        store.write_push(push("learned_only", i, repeat=2, valid=i != 1))  # complete but one invalid
    for i in range(3):
        store.write_push(push("open_loop", i, repeat=0))  # complete: kept
    store.write_push(push("open_loop", 0, repeat=1))  # cut short: its trials cannot go on either
    assert campaign_cli.discard_cut_short(c, store, ["learned_only"]) == [
        "discarded learned_only/r1: 2 stored pushes moved to discarded_pushes, learning run cut short "
        "(2 of 3 pushes valid, 0 invalid): it re-runs from its first push",
        "discarded learned_only/r2: 3 stored pushes moved to discarded_pushes, learning run cut short "
        "(2 of 3 pushes valid, 1 invalid): it re-runs from its first push"]
    assert campaign_cli.discard_cut_short(c, store) == [
        "discarded open_loop/r1: 1 stored pushes moved to discarded_pushes, block 0 of 1 cut short "
        "(1 of 3 pushes valid, 0 invalid): it re-runs from its first push"]
    assert store.done() == {("learned_only", 0, i) for i in range(3)} | {("open_loop", 0, i) for i in range(3)}
    assert campaign_cli.discard_cut_short(c, store) == []
    store.close()


def test_resume_discards_only_the_non_learning_block_cut_short(tmp_path, campaign_text):
    """Push i of a non-learning mode is in block i % workers: the complete block stays, the other re-runs."""
    c, _ = cf.load(write(tmp_path, campaign_text(modes=("open_loop",), count=5, workers=2)))
    assert c.workers == 2
    store = ResultStore(tmp_path / "out")
    for i in (0, 2, 4, 1):  # block 0 (0, 2, 4) complete, block 1 (1, 3) cut after its first push
        store.write_push(push("open_loop", i))
    assert campaign_cli.discard_cut_short(c, store) == [
        "discarded open_loop/r0: 1 stored pushes moved to discarded_pushes, block 1 of 2 cut short "
        "(1 of 2 pushes valid, 0 invalid): it re-runs from its first push"]
    assert store.done() == {("open_loop", 0, i) for i in (0, 2, 4)}
    pending = [p for p in cf.plan(c) if (p.mode, p.repeat, p.index) not in store.done()]
    assert [(b.part, [p.index for p in b.pushes]) for b in protocol.blocks(pending, c.workers)] == [(1, [1, 3])]
    store.close()


def test_reset_learners_deletes_only_the_runs_folders_inside_models(tmp_path):
    out = tmp_path / "out"
    for run in ("learned_only-r0", "learned_only-r1"):
        (out / "models" / run / "w0").mkdir(parents=True)
        (out / "models" / run / "w0" / "current").write_text("v00000003")
    outside = tmp_path / "precious"
    outside.mkdir()
    (outside / "keep").write_text("x")
    (out / "models" / "learned-r0").symlink_to(outside)
    gone = campaign_cli.reset_learners(out, {("learned_only", 1), ("learned", 0), ("learned_only", 7)})
    assert gone == [out / "models" / "learned_only-r1"]
    assert not (out / "models" / "learned_only-r1").exists() and (out / "models" / "learned_only-r0").exists()
    assert (outside / "keep").exists()  # a symlink is never followed


class FakeRunner:
    """run_campaign without a stack: stores the first ``cut`` pending pushes as measured."""

    def __init__(self, cut: int | None = None, on_store=None):
        self.cut, self.on_store, self.pending = cut, on_store, []

    def __call__(self, c, pending, store, out, workers, in_process=False, attach=None, record=None):
        from orchestrator.campaign_runner import Progress

        self.pending.append([(p.mode, p.repeat, p.index) for p in pending])
        if self.on_store is not None:
            self.on_store(store)
        for p in pending[:self.cut]:
            store.write_push(push(p.mode, p.index, repeat=p.repeat))
        return Progress(total=len(pending))


def test_run_and_report_resume_replays_a_cut_short_learning_run_from_zero(tmp_path, monkeypatch, capsys,
                                                                          campaign_text):
    import orchestrator.campaign_runner as runner

    path, out = write(tmp_path, campaign_text(modes=("learned_only",), repeats=2, count=3)), tmp_path / "out"
    fake = FakeRunner(cut=4)  # r0 complete, r1 cut after its first push
    monkeypatch.setattr(runner, "run_campaign", fake)
    assert campaign_cli.run_and_report(path, out, in_process=True) == 0
    for run in ("learned_only-r0", "learned_only-r1"):
        (out / "models" / run).mkdir(parents=True)  # what a service backend saves
    capsys.readouterr()
    fake.cut = None
    assert campaign_cli.run_and_report(path, out, resume=True, in_process=True) == 0
    printed = capsys.readouterr().out.splitlines()
    assert [line for line in printed if line.startswith("discarded ")] == [
        "discarded learned_only/r1: 1 stored pushes moved to discarded_pushes, learning run cut short "
        "(1 of 3 pushes valid, 0 invalid): it re-runs from its first push"]
    assert fake.pending[1] == [("learned_only", 1, 0), ("learned_only", 1, 1), ("learned_only", 1, 2)]
    assert (out / "models" / "learned_only-r0").exists() and not (out / "models" / "learned_only-r1").exists()


# ------------------------------------------------------------------ 3. database faults: one line, exit 2
def write(tmp_path: Path, text: str, name: str = "c.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def big_database(out: Path, n: int = 400) -> Path:
    """A real campaign database with ``n`` pushes and trials."""
    store = ResultStore(out)
    store.write_campaign("st", "c.toml", "ab" * 32, "v0", {}, {}, "in-process")
    for i in range(n):
        trial = store.new_trial(0, f"st-w{i:05d}", "analytic", i)
        store.write_push(push("analytic", i, fell=i % 3 == 0, n_sizes=5))
        assert trial == i + 1
    store.close()
    return out / DB_NAME


def leaf_pages(db_path: Path, table: str) -> tuple[list[int], int]:
    con = sqlite3.connect(db_path)
    try:
        pages = [p for (p,) in con.execute("SELECT pageno FROM dbstat WHERE name = ? AND pagetype = 'leaf' "
                                           "ORDER BY pageno", (table,))]
        return pages, con.execute("PRAGMA page_size").fetchone()[0]
    finally:
        con.close()


def checks(db_path: Path) -> tuple[str, str]:
    con = sqlite3.connect(db_path)
    try:
        return tuple(con.execute(f"PRAGMA {p}(1)").fetchone()[0] for p in ("quick_check", "integrity_check"))
    finally:
        con.close()


def test_report_on_a_missing_folder_a_file_and_a_folder_without_database(tmp_path):
    missing = tmp_path / "nope"
    a_file = write(tmp_path, "x", "plain.txt")
    empty = tmp_path / "empty"
    empty.mkdir()
    procs = clis(("report", str(missing)), ("report", str(a_file)), ("report", str(empty)))
    assert one_line_error(procs[0]) == f"biped campaign: {missing}: no such folder"
    assert one_line_error(procs[1]) == f"biped campaign: {a_file}: not a folder"
    assert one_line_error(procs[2]) == f"biped campaign: {empty / DB_NAME}: no campaign database"


def report_and_resume(tmp_path: Path, campaign_text, make_db) -> tuple[list[Path], list[subprocess.CompletedProcess]]:
    """``biped campaign report`` of one folder and ``run --resume`` of another, each holding the database
    file ``make_db(path)`` makes (at the same time); the two folders and the two results."""
    outs = [tmp_path / "report", tmp_path / "resume"]
    for out in outs:
        out.mkdir()
        make_db(out / DB_NAME)
    path = write(tmp_path, campaign_text())
    return outs, clis(("report", str(outs[0])), ("run", str(path), "--out", str(outs[1]), "--resume", "--in-process"))


def test_garbage_header_is_not_a_sqlite_database(tmp_path, campaign_text):
    outs, procs = report_and_resume(tmp_path, campaign_text, lambda db: db.write_bytes(os.urandom(8192)))
    for out, proc in zip(outs, procs):  # report, resume
        assert one_line_error(proc) == (f"biped campaign: {out / DB_NAME}: not a SQLite database "
                                        "(its header is not 'SQLite format 3')")


def test_an_empty_database_file_is_refused_not_taken_for_a_fresh_campaign(tmp_path, campaign_text):
    outs, procs = report_and_resume(tmp_path, campaign_text, Path.touch)
    for out, proc in zip(outs, procs):  # report, resume
        assert one_line_error(proc) == (f"biped campaign: {out / DB_NAME}: the file is empty (0 bytes), not a "
                                        "campaign database; remove it to start afresh")
        assert (out / DB_NAME).stat().st_size == 0  # nothing was written into it


def test_a_corrupt_trials_page_is_found_by_the_integrity_check(tmp_path, campaign_text):
    db = big_database(tmp_path / "out")
    pages, page_size = leaf_pages(db, "trials")
    assert len(pages) >= 3
    data = bytearray(db.read_bytes())
    at = (pages[len(pages) // 2] - 1) * page_size + 8  # a trials page's cell pointers, after its 8-byte header
    data[at:at + 64] = b"\xa5" * 64
    db.write_bytes(bytes(data))
    assert checks(db)[1] != "ok"
    for proc in clis(("report", str(tmp_path / "out")),
                     ("run", str(write(tmp_path, campaign_text())), "--out", str(tmp_path / "out"), "--resume",
                      "--in-process")):
        line = one_line_error(proc)
        assert line.startswith(f"biped campaign: {db}: corrupt database (integrity_check: On tree page "
                               f"{pages[len(pages) // 2]} cell "), line


def test_a_damaged_pushes_row_only_integrity_check_finds(tmp_path):
    """A byte of a mode name changed in a pushes page: the page is sound (quick_check says ok) but the row
    no longer matches the UNIQUE index; integrity_check, which the store runs, finds it."""
    db = big_database(tmp_path / "out")
    pages, page_size = leaf_pages(db, "pushes")
    data = bytearray(db.read_bytes())
    page = pages[len(pages) // 2]
    start = (page - 1) * page_size
    at = data.find(b"analytic", start + page_size // 2, start + page_size)
    assert at > 0
    data[at + 7] = ord("X")
    db.write_bytes(bytes(data))
    quick, full = checks(db)
    assert quick == "ok" and "missing from index sqlite_autoindex_pushes_1" in full
    line = one_line_error(cli("report", str(tmp_path / "out")))
    assert line.startswith(f"biped campaign: {db}: corrupt database (integrity_check: row ")
    assert line.endswith(" missing from index sqlite_autoindex_pushes_1)")
    with pytest.raises(ResultStoreError, match="corrupt database"):
        ResultStore(tmp_path / "out", check=True)


def test_full_disk_during_write_push_raises_the_sqlite_error_not_the_rollback(tmp_path):
    store = ResultStore(tmp_path)
    store.write_push(push(i=0))
    pages = store._db.execute("PRAGMA page_count").fetchone()[0]
    store._db.execute(f"PRAGMA max_page_count = {pages}")  # SQLITE_FULL on the next new page
    with pytest.raises(ResultStoreError) as err:
        store.write_push(push(i=1, n_sizes=5000))  # needs overflow pages
    assert str(err.value) == f"{tmp_path / DB_NAME}: cannot store push open_loop/r0/1: database or disk is full"
    assert isinstance(err.value.__cause__, sqlite3.OperationalError)
    assert not store._db.in_transaction
    store._db.execute("PRAGMA max_page_count = 1073741823")
    store.write_push(push(i=1, n_sizes=5000))  # the store goes on: nothing half-written
    assert store.done() == {("open_loop", 0, 0), ("open_loop", 0, 1)} and store.counts() == (2, 0, 0)
    store.close()


def test_full_disk_during_a_run_is_one_line_and_exit_2(tmp_path, monkeypatch, capsys, campaign_text):
    import orchestrator.campaign_runner as runner

    def fill(store):
        pages = store._db.execute("PRAGMA page_count").fetchone()[0]
        store._db.execute(f"PRAGMA max_page_count = {pages}")
        store.write_push(push(i=0, n_sizes=5000))

    monkeypatch.setattr(runner, "run_campaign", FakeRunner(on_store=fill))
    out = tmp_path / "out"
    assert campaign_cli.run_and_report(write(tmp_path, campaign_text()), out, in_process=True) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"biped campaign: {out / DB_NAME}: cannot store push open_loop/r0/0: database or disk is full"]


def run_read_only(folder: Path, *calls: tuple[str, ...]) -> tuple[list[subprocess.CompletedProcess], str]:
    """``biped campaign ARGS`` for each ARGS of ``calls`` (at the same time) with ``folder`` read-only, and the
    strerror to expect when creating in it. Not root: chmod 555. Root (chmod does not restrict it): a private
    user + mount namespace per call where ``folder`` is bind-mounted read-only, so the write really fails
    (EROFS), and the mount vanishes with the process."""
    if os.geteuid() != 0:
        folder.chmod(0o555)
        try:
            return clis(*calls), "Permission denied"
        finally:
            folder.chmod(0o755)
    if shutil.which("unshare") is None:
        pytest.skip("root without unshare: no way to make a folder read-only for root")
    script = 'mount --bind "$0" "$0" && mount -o remount,bind,ro "$0" && exec "$@"'

    def in_namespace(args: tuple[str, ...]) -> subprocess.CompletedProcess:
        return subprocess.run(["unshare", "--user", "--map-root-user", "--mount", "sh", "-c", script, str(folder),
                               sys.executable, "-m", "orchestrator.cli", "campaign", *args],
                              capture_output=True, text=True, timeout=120)

    procs = at_once(*[lambda args=args: in_namespace(args) for args in calls])
    for proc in procs:
        if "mount" in proc.stderr and "biped campaign" not in proc.stderr:
            pytest.skip(f"root, and no read-only bind mount possible here: {proc.stderr.strip()}")
    return procs, "Read-only file system"


def test_a_read_only_folder_is_one_line(tmp_path, campaign_text):
    path = write(tmp_path, campaign_text())
    ro = tmp_path / "ro"
    ro.mkdir()
    (into, below), strerror = run_read_only(ro, ("run", str(path), "--out", str(ro), "--in-process"),
                                            ("run", str(path), "--out", str(ro / "sub"), "--in-process"))
    assert one_line_error(into) == (f"biped campaign: {ro}: the folder is not writable "
                                    "(the database writes its journal there)")
    assert one_line_error(below) == f"biped campaign: {ro / 'sub'}: cannot create the folder: {strerror}"
    big_database(ro, n=5)  # a stored campaign in a folder that became read-only
    (proc,), _ = run_read_only(ro, ("run", str(path), "--out", str(ro), "--resume", "--in-process"))
    assert one_line_error(proc) == (f"biped campaign: {ro}: the folder is not writable "
                                    "(the database writes its journal there)")
    assert sorted(p.name for p in ro.iterdir()) == [DB_NAME]


def test_an_out_folder_below_a_file_cannot_be_created(tmp_path, campaign_text):
    a_file = write(tmp_path, "x", "plain.txt")
    out = a_file / "out"
    path = write(tmp_path, campaign_text())
    below, into = clis(("run", str(path), "--out", str(out), "--in-process"),
                       ("run", str(path), "--out", str(a_file), "--in-process"))
    assert one_line_error(below) == f"biped campaign: {out}: cannot create the folder: Not a directory"
    assert one_line_error(into) == f"biped campaign: {a_file}: not a folder"


# ------------------------------------------------------------------ 4. bounded, safe campaign files
@pytest.mark.parametrize("name", ["../../escape", "..", ".hidden", "a..b", "a/b", "a b", "ü"])
def test_a_campaign_name_cannot_leave_runs(tmp_path, name, campaign_text):
    path = write(tmp_path, campaign_text(name=name))
    with pytest.raises(cf.CampaignError) as err:
        cf.load(path)
    assert str(err.value) == (f"{path}: name: {name!r}: only letters, digits, '_', '.' and '-', no leading '.' "
                              "and no '..' (it names the folder runs/<name>)")


def test_an_escaping_name_is_one_line_and_creates_nothing(tmp_path, campaign_text):
    work = tmp_path / "a" / "b"
    work.mkdir(parents=True)
    path = write(work, campaign_text(name="../../escape"))
    line = one_line_error(cli("run", str(path), "--in-process", cwd=work))
    assert line == f"biped campaign: {path}: name: '../../escape': only letters, digits, " \
                   "'_', '.' and '-', no leading '.' and no '..' (it names the folder runs/<name>)"
    assert sorted(p.name for p in work.iterdir()) == ["c.toml"] and not (tmp_path / "escape").exists()


@pytest.mark.parametrize("name", ["quick", "fig6_seeds-2.v1"])
def test_plain_campaign_names_are_valid(tmp_path, name, campaign_text):
    assert cf.load(write(tmp_path, campaign_text(name=name)))[0].name == name


def test_the_default_out_folder_and_the_database_stay_inside(tmp_path, campaign_text):
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (tmp_path / "runs").mkdir()
    (tmp_path / "runs" / "st").symlink_to(elsewhere)
    path = write(tmp_path, campaign_text())
    out = tmp_path / "out"
    out.mkdir()
    (out / DB_NAME).symlink_to(elsewhere / DB_NAME)
    default, given = at_once(lambda: cli("run", str(path), "--in-process", cwd=tmp_path),
                             lambda: cli("run", str(path), "--out", str(out), "--in-process"))
    assert one_line_error(default) == f"biped campaign: {path}: name: 'st' leads outside runs/ ({elsewhere})"
    assert one_line_error(given) == f"biped campaign: {out}: its {DB_NAME} or models/ resolves outside it (a symlink?)"
    assert list(elsewhere.iterdir()) == []


def test_the_plan_size_is_bounded_before_planning(tmp_path, campaign_text):
    path = write(tmp_path, campaign_text(modes=("open_loop", "analytic", "learned", "learned_only"), repeats=1000,
                                         count=100_000))
    started = time.monotonic()
    run, validate = clis(("run", str(path), "--out", str(tmp_path / "out"), "--in-process"), ("validate", str(path)))
    line = one_line_error(run)
    assert line == (f"biped campaign: {path}: push.count: (modes x count + learning modes x train.pushes) x "
                    f"repeats = (4 x 100000 + 2 x 0) x 1000 = 400000000 "
                    f"pushes planned, at most {cf.MAX_PLANNED_PUSHES} allowed")
    assert one_line_error(validate) == line
    assert time.monotonic() - started < 60 and not (tmp_path / "out").exists()
    ok = write(tmp_path, campaign_text(modes=("open_loop", "analytic"), repeats=1, count=100_000), "ok.toml")
    assert len(cf.plan(cf.load(ok)[0])) == 200_000 == cf.MAX_PLANNED_PUSHES


@pytest.mark.parametrize("edit, key", [
    (("jitter = 0.4", "jitter = 1e308"), "push.jitter"),
    (("jitter = 0.4", "jitter = 60.5"), "push.jitter"),
    (("jitter = 0.4", "jitter = nan"), "push.jitter"),
    (("values = [0.5, 1.0]", "values = [0.5, 1e308]"), "push.impulse.values[1]"),
    (("values = [0.5, 1.0]", "values = [0.5, 100.5]"), "push.impulse.values[1]"),
    (("{ values = [0.5, 1.0] }", "{ uniform = [0.5, 1e300] }"), "push.impulse.uniform[1]"),
    (("window = 1.5", "window = 1.5\ndirection = [nan, 0.0]"), "push.direction"),
    (("window = 1.5", "window = 1.5\ndirection = [1.0, inf]"), "push.direction"),
])
def test_huge_or_non_finite_numbers_are_refused(tmp_path, edit, key, campaign_text):
    path = write(tmp_path, campaign_text().replace(*edit))
    with pytest.raises(cf.CampaignError) as err:
        cf.load(path)
    assert str(err.value).startswith(f"{path}: {key}: ") and "\n" not in str(err.value)


def test_jitter_1e308_is_one_line_not_an_overflow_traceback(tmp_path, campaign_text):
    path = write(tmp_path, campaign_text(jitter=1e308))
    run, validate = clis(("run", str(path), "--out", str(tmp_path / "out"), "--in-process"), ("validate", str(path)))
    line = one_line_error(run)
    assert line == f"biped campaign: {path}: push.jitter: Expected `float` <= 60.0"
    assert not (tmp_path / "out").exists()
    assert one_line_error(validate) == line


def test_the_impulse_bound_is_the_push_message_limit():
    from interfaces.experiment import Push

    impulse = next(f for f in msgspec.inspect.type_info(Push).fields if f.name == "impulse")
    assert impulse.type.type.le == cf.MAX_IMPULSE == 100.0


def test_impulses_above_the_plants_maximum_are_refused_before_anything_runs(tmp_path, campaign_text):
    """The plant refuses a push above SimConfig.max_push_impulse (push_limit): a campaign planning one could only
    store invalid pushes, so it is an error of the file, unless the file raises the plant's maximum."""
    path = write(tmp_path, campaign_text().replace("values = [0.5, 1.0]", "values = [0.5, 25.0]"))
    with pytest.raises(cf.CampaignError, match=r"push.impulse: 25.0 N s is above the plant's max_push_impulse"):
        cf.load(path)
    raised = write(tmp_path, campaign_text().replace("values = [0.5, 1.0]", "values = [0.5, 25.0]")
                   + "\n[params.sim]\nmax_push_impulse = 30.0\n", "raised.toml")
    assert cf.load(raised)[0].params.sim.max_push_impulse == 30.0
