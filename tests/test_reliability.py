"""Bad input and faults (issue 13; docs/reliability.md): each gets a clear error that
names the option, field or file, a non-zero exit status, no traceback, and nothing saved before
is lost or rewritten. The concurrency cases run two real processes."""

from __future__ import annotations

import contextlib
import csv
import json
import os
import pickle
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import pytest
from helpers import CrashAt

import maisac.cli as cli
from maisac.checkpoint import CHECKPOINT_NAME, load_checkpoint
from maisac.cli import main
from maisac.collect import TrainingDiverged
from maisac.runfolder import LOCK_NAME, RunFolderBusy, run_folder_lock, to_json

PENDULUM = ["--env", "Pendulum-v1", "--profile", "smoke", "--hp", "steps_per_epoch=10"]
PENDULUM += ["--eval-every", "0", "--checkpoint-every", "1", "--quiet"]
# subprocesses run this checkout's maisac (python -m maisac.cli), whatever is installed
_PATHS = [str(Path(__file__).resolve().parents[1]), os.environ.get("PYTHONPATH", "")]
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in _PATHS if p)}


def run_cli(argv):
    """main(argv) -> (rc, stdout, stderr), argparse's exits included."""
    import contextlib
    import io

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = main([str(a) for a in argv])
        except SystemExit as exc:
            rc = exc.code
    return rc, out.getvalue(), err.getvalue()


def snapshot(folder: Path) -> dict[str, bytes]:
    """Every file of a folder (the lock file aside), by name: to show nothing was touched."""
    return {
        str(p.relative_to(folder)): p.read_bytes()
        for p in sorted(folder.rglob("*"))
        if p.is_file() and p.name != LOCK_NAME
    }


def epochs_of(folder: Path) -> list[int]:
    with open(folder / "metrics.csv", newline="") as fh:
        return [int(r["epoch"]) for r in csv.DictReader(fh)]


def refused(argv, *words, folder: Path | None = None):
    """Run argv; it must fail with every word in stderr, no traceback, ``folder`` unchanged."""
    before = snapshot(folder) if folder is not None else None
    rc, out, err = run_cli(argv)
    assert rc not in (0, None), (argv, out, err)
    assert "Traceback" not in err, err
    for word in words:
        assert word in err, (word, err)
    if folder is not None:
        assert snapshot(folder) == before, "a refused command changed the run folder"
    return err


@pytest.fixture(scope="module")
def maisac_run(tmp_path_factory):
    """A finished 4-epoch smoke run on the maisac environment."""
    out = tmp_path_factory.mktemp("maisac") / "run"
    args = ["train", "--profile", "smoke", "--epochs", "4", "--checkpoint-every", "1"]
    rc, _, err = run_cli([*args, "--out", out, "--quiet"])
    assert rc == 0, err
    return out


@pytest.fixture
def run_copy(maisac_run, tmp_path):
    dst = tmp_path / "copy"
    shutil.copytree(maisac_run, dst)
    return dst


@pytest.fixture
def pendulum_run(tmp_path):
    out = tmp_path / "pend"
    rc, _, err = run_cli(["train", *PENDULUM, "--epochs", "3", "--out", out])
    assert rc == 0, err
    return out


# ----------------------------------------------------------------------------- item 1
def test_a_plain_resume_continues_to_the_epochs_last_asked_for(pendulum_run, monkeypatch):
    """Extend a 3-epoch run to 8, stop it in epoch 5: a plain --resume goes on to 8 (run.json
    records the target of each resume) instead of doing nothing."""
    real = cli.make_env
    monkeypatch.setattr(cli, "make_env", lambda spec, **kw: CrashAt(real(spec, **kw), 10 + 5))
    rc, _, err = run_cli(["train", "--out", pendulum_run, "--resume", "--epochs", "8", "--quiet"])
    assert rc == 130 and "interrupted" in err  # stopped in epoch 5, after epoch 4's checkpoint
    monkeypatch.setattr(cli, "make_env", real)
    run = json.loads((pendulum_run / "run.json").read_text())
    assert run["hyperparameters"]["epochs"] == 8
    assert [(r["from_epoch"], r["epochs"]) for r in run["resumes"]] == [(4, 8)]

    rc, out, err = run_cli(["train", "--out", pendulum_run, "--resume", "--quiet"])
    assert rc == 0, err
    summary = json.loads(out)
    assert summary["epochs"] == 8 and summary["last_epoch"]["epoch"] == 8
    assert epochs_of(pendulum_run) == list(range(1, 9))
    assert load_checkpoint(pendulum_run / CHECKPOINT_NAME)["epoch"] == 8


def test_a_copied_run_folder_names_itself_after_a_resume(pendulum_run, tmp_path):
    copy = tmp_path / "copied"
    shutil.copytree(pendulum_run, copy)
    assert json.loads((copy / "run.json").read_text())["run"]["out_dir"] == str(pendulum_run)
    rc, _, err = run_cli(["train", "--out", copy, "--resume", "--epochs", "4", "--quiet"])
    assert rc == 0, err
    assert json.loads((copy / "run.json").read_text())["run"]["out_dir"] == str(copy)
    assert epochs_of(pendulum_run) == [1, 2, 3]  # the original is not touched


def test_a_run_folder_of_the_previous_format_still_resumes(pendulum_run):
    """run.json as the code before this change wrote it (resume entries without 'epochs', no
    lock file): it resumes, and a plain --resume takes its hyperparameters.epochs."""
    run = json.loads((pendulum_run / "run.json").read_text())
    run["resumes"] = [{"at": "2026-01-01T00:00:00+0000", "from_epoch": 2, "command": None}]
    (pendulum_run / "run.json").write_text(json.dumps(run, indent=2) + "\n")
    (pendulum_run / LOCK_NAME).unlink(missing_ok=True)
    rc, out, err = run_cli(["train", "--out", pendulum_run, "--resume", "--epochs", "4", "--quiet"])
    assert rc == 0, err
    assert json.loads(out)["epochs"] == 4 and epochs_of(pendulum_run) == [1, 2, 3, 4]


# ----------------------------------------------------------------------------- item 2
def _wait_for(predicate, what, proc=None, timeout=120.0):
    t0 = time.monotonic()
    while not predicate():
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"{what}: the process ended early: {proc.stderr.read()}")
        if time.monotonic() - t0 > timeout:
            raise AssertionError(f"{what}: not within {timeout} s")
        time.sleep(0.05)


def test_a_second_writer_on_a_run_folder_is_refused_and_a_killed_one_does_not_block(tmp_path):
    """Two real `maisac train` processes on one folder (a run and a --resume of it): the second
    is refused and changes nothing; after the first is killed (SIGKILL) the run resumes and
    metrics.csv holds every epoch once, in order."""
    out = tmp_path / "C"
    first = [sys.executable, "-m", "maisac.cli", "train", *PENDULUM, "--epochs", "100000"]
    first += ["--checkpoint-every", "20"]  # (the last --checkpoint-every wins)
    p1 = subprocess.Popen(
        [*first, "--out", str(out)], env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    try:
        _wait_for(lambda: (out / CHECKPOINT_NAME).exists(), "first checkpoint", p1)
        lock_text = (out / LOCK_NAME).read_text()
        assert json.loads(lock_text)["pid"] == p1.pid
        second = [sys.executable, "-m", "maisac.cli", "train", "--out", str(out), "--resume"]
        p2 = subprocess.run(
            [*second, "--epochs", "100001", "--quiet"],
            env=ENV,
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert p2.returncode == 2, p2.stderr
        assert "is in use by another maisac process" in p2.stderr and str(p1.pid) in p2.stderr
        assert "Traceback" not in p2.stderr
        assert p1.poll() is None  # the first goes on
        # a fresh run with --force is refused too, before it deletes anything
        before = epochs_of(out)
        rc, _, err = run_cli(["train", *PENDULUM, "--out", out, "--force"])
        assert rc == 2 and "in use" in err
        assert epochs_of(out)[: len(before)] == before
        run = json.loads((out / "run.json").read_text())
        assert run["resumes"] == []  # the refused --resume did not note itself
    finally:
        p1.send_signal(signal.SIGKILL)
        p1.wait(timeout=60)
        p1.stdout.close()
        p1.stderr.close()
    assert p1.returncode == -signal.SIGKILL
    done = load_checkpoint(out / CHECKPOINT_NAME)["epoch"]
    rc, _, err = run_cli(["train", "--out", out, "--resume", "--epochs", done + 2, "--quiet"])
    assert rc == 0, err
    assert epochs_of(out) == list(range(1, done + 3))


_HOLD = (
    "import sys\nfrom maisac.runfolder import run_folder_lock\n"
    "with run_folder_lock(sys.argv[1]):\n    print('locked', flush=True)\n    sys.stdin.read()\n"
)


@pytest.fixture
def holder():
    """Start a real process that holds a folder's lock: holder(folder) -> Popen."""
    procs = []

    def start(folder):
        folder.mkdir(parents=True, exist_ok=True)
        p = subprocess.Popen(
            [sys.executable, "-c", _HOLD, str(folder)],
            env=ENV,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        procs.append(p)
        assert p.stdout.readline().strip() == "locked", p.stderr.read()
        return p

    yield start
    for p in procs:
        if p.poll() is None:
            p.kill()
        p.wait(timeout=60)
        for f in (p.stdin, p.stdout, p.stderr):
            f.close()


def test_reproduce_refuses_a_run_another_process_works_on(tmp_path, holder):
    """A second process on one of reproduce's run folders is refused (before it writes), and the
    lock of a SIGKILLed process does not stay."""
    from maisac.experiments import reproduce

    run_dir = tmp_path / "runs" / "smoke" / "sac-proposed-seed0"
    p = holder(run_dir)
    with pytest.raises(RunFolderBusy, match="sac-proposed-seed0 is in use"):
        reproduce("fig4", "smoke", [0], tmp_path, jobs=1)
    assert sorted(x.name for x in run_dir.iterdir()) == [LOCK_NAME]
    p.send_signal(signal.SIGKILL)
    p.wait(timeout=60)
    reproduce("fig4", "smoke", [0], tmp_path, jobs=1)
    assert (run_dir / "eval.json").exists()
    with run_folder_lock(run_dir), run_folder_lock(run_dir):  # re-entrant in one process
        pass


def _reproduce_with_two_workers(out: Path) -> tuple[subprocess.Popen, list[Path], list[int]]:
    """`maisac reproduce` of two endless runs on two workers, in a session of its own, once
    both have written a checkpoint: the process, the two run folders, the workers' pids."""
    cmd = [sys.executable, "-m", "maisac.cli", "reproduce", "fig4", "--profile", "smoke"]
    cmd += ["--seeds", "0", "1", "--jobs", "2", "--hp", "epochs=100000", "--out", str(out)]
    # SIGINT as in a terminal: a test suite started in the background (`cmd &` without job
    # control) ignores SIGINT, and its children would inherit that
    sigint = lambda: signal.signal(signal.SIGINT, signal.SIG_DFL)  # noqa: E731
    p = subprocess.Popen(
        cmd, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True, preexec_fn=sigint,
    )  # fmt: skip
    ckpts = lambda: sorted(out.glob(f"runs/*/*/{CHECKPOINT_NAME}"))  # noqa: E731
    _wait_for(lambda: len(ckpts()) >= 2, "two runs' checkpoints", p)
    folders = [c.parent for c in ckpts()]
    pids = [json.loads((f / LOCK_NAME).read_text())["pid"] for f in folders]
    assert p.pid not in pids and len(set(pids)) == 2  # the two workers
    return p, folders, pids


def _gone(pid: int) -> bool:
    """The process has ended (a zombie not yet reaped by init counts as ended)."""
    try:
        os.kill(pid, 0)
        stat = Path(f"/proc/{pid}/stat")
        return stat.exists() and stat.read_text().rsplit(")", 1)[1].split()[0] == "Z"
    except (ProcessLookupError, FileNotFoundError):
        return True


def _kill_session(p: subprocess.Popen) -> None:
    with contextlib.suppress(ProcessLookupError):
        os.killpg(p.pid, signal.SIGKILL)  # the parent and any worker left
    p.communicate(timeout=60)


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_an_interrupted_reproduce_stops_its_workers_and_their_runs_resume(tmp_path, signum):
    """SIGINT or SIGTERM to `maisac reproduce --jobs 2` alone (not to its workers, as Ctrl-C
    would): it stops its worker processes and exits, instead of waiting for their runs to
    end; each run folder then resumes from its checkpoint."""
    p, folders, pids = _reproduce_with_two_workers(tmp_path / "R")
    try:
        p.send_signal(signum)
        _, err = p.communicate(timeout=90)
    finally:
        _kill_session(p)
    assert p.returncode != 0 and "the workers were stopped" in err, err
    assert all(_gone(pid) for pid in pids)
    for f in folders:
        done = load_checkpoint(f / CHECKPOINT_NAME, buffer_rows=False)["epoch"]
        rc, _, err = run_cli(["train", "--out", f, "--resume", "--epochs", done + 1, "--quiet"])
        assert rc == 0, err
        assert epochs_of(f) == list(range(1, done + 2))


def test_the_workers_of_a_killed_reproduce_do_not_go_on(tmp_path):
    """SIGKILL to the `reproduce` process: its workers notice and end within seconds."""
    p, _, pids = _reproduce_with_two_workers(tmp_path / "R")
    try:
        p.send_signal(signal.SIGKILL)
        p.wait(timeout=60)
        _wait_for(lambda: all(_gone(pid) for pid in pids), "the workers' end", timeout=30)
    finally:
        _kill_session(p)


def test_duplicate_seeds_run_once(tmp_path):
    rc, _, err = run_cli(
        ["reproduce", "fig4", "--profile", "smoke", "--seeds", "0", "0", "--jobs", "2"]
        + ["--out", tmp_path]
    )
    assert rc == 0, err
    assert "each seed runs once" in err
    with open(tmp_path / "fig4.csv", newline="") as fh:
        assert [r["seed"] for r in csv.DictReader(fh)] == ["0"]
    assert json.loads((tmp_path / "fig4.json").read_text())["seeds"] == [0]
    assert epochs_of(tmp_path / "runs" / "smoke" / "sac-proposed-seed0") == [1, 2]


# ----------------------------------------------------------------------------- items 3-6
RESUME = ["--resume", "--epochs", "6", "--quiet"]


def _edit_run_json(folder, edit):
    run = json.loads((folder / "run.json").read_text())
    edit(run)
    (folder / "run.json").write_text(json.dumps(run))


def _edit_metrics(folder, edit):
    """Rewrite metrics.csv as edit(its lines) (header first, line endings kept)."""
    path = folder / "metrics.csv"
    path.write_bytes("".join(edit(path.read_bytes().decode().splitlines(True))).encode())


@pytest.mark.parametrize(
    ("damage", "words"),
    [
        (lambda d: (d / "metrics.csv").write_text("garbage\n1,2\n"), ["metrics.csv, line 1"]),
        (
            lambda d: _edit_metrics(d, lambda ls: [*ls[:2], "x" + ls[2][1:], *ls[3:]]),
            ["metrics.csv, line 3", "epoch is 'x'"],
        ),
        (
            lambda d: _edit_metrics(d, lambda ls: [ls[0], ls[1], ls[3], ls[2], ls[4]]),
            ["metrics.csv, line 3", "out of order or written twice"],
        ),
        (
            lambda d: _edit_metrics(d, lambda lines: [*lines[:3], "3,1\r\n", *lines[4:]]),
            ["metrics.csv, line 4", "fields, the header has"],
        ),
        (
            lambda d: _edit_metrics(d, lambda ls: ls[:3]),
            ["metrics.csv holds 2 epoch rows, but the checkpoint is at epoch 4"],
        ),
        (lambda d: (d / "metrics.csv").unlink(), ["metrics.csv is missing"]),
        (lambda d: (d / "run.json").write_text("{}"), ["run.json is damaged", "'algorithm'"]),
        (lambda d: (d / "run.json").write_text("garbage"), ["run.json is damaged (not JSON"]),
        (lambda d: (d / "run.json").unlink(), ["run.json is missing"]),
        (
            lambda d: (d / "run.json").write_text(
                json.dumps({"algorithm": "sac", "hyperparameters": {}, "env": {}, "seed": 0})
            ),
            ["run.json is damaged: 'env' has no 'id'"],
        ),
        (
            lambda d: _edit_run_json(d, lambda r: r["run"].update(threads="many")),
            ["run.json is damaged: run: "],
        ),
        (
            lambda d: _edit_run_json(d, lambda r: r["env"]["scenario"].update(n_uav=-3)),
            ["run.json is damaged: env.scenario: n_uav"],
        ),
        (lambda d: (d / "scenario.json").unlink(), ["scenario.json is missing"]),
        (lambda d: (d / "scenario.json").write_text("garbage"), ["scenario.json is damaged"]),
        (
            lambda d: (d / "scenario.json").write_text(
                json.dumps({**json.loads((d / "scenario.json").read_text()), "k_users": 4})
            ),
            ["scenario.json differs from the run's scenario in k_users"],
        ),
    ],
    ids=[
        "metrics-header",
        "metrics-row",
        "metrics-order",
        "metrics-short-row",
        "metrics-fewer-rows",
        "metrics-missing",
        "run.json-empty",
        "run.json-garbage",
        "run.json-missing",
        "run.json-no-env-id",
        "run.json-bad-run-setting",
        "run.json-bad-scenario",
        "scenario.json-missing",
        "scenario.json-garbage",
        "scenario.json-other",
    ],
)
def test_a_damaged_run_folder_is_refused_naming_the_file(run_copy, damage, words):
    damage(run_copy)
    refused(["train", "--out", run_copy, *RESUME], str(run_copy), *words, folder=run_copy)


def test_resume_to_fewer_epochs_is_refused_and_to_as_many_changes_nothing(run_copy):
    refused(["train", "--out", run_copy, "--resume", "--epochs", "3"], "epochs", "done 4")
    before = snapshot(run_copy)
    rc, out, err = run_cli(["train", "--out", run_copy, "--resume", "--quiet"])
    assert rc == 0 and "already at epoch 4 of 4" in err
    summary = json.loads(out)
    assert summary["epochs"] == 4 and summary["last_epoch"]["epoch"] == 4
    assert snapshot(run_copy) == before


def test_a_nan_at_epoch_1_says_no_checkpoint_was_written(tmp_path):
    err = refused(["train", *PENDULUM, "--hp", "lr=1e30", "--out", tmp_path / "n"], "epoch 1")
    assert "no checkpoint was written yet" in err and "last good checkpoint" not in err


def test_a_nan_after_a_checkpoint_names_it(tmp_path, monkeypatch):
    import maisac.sac
    from maisac.sac import SACConfig
    from maisac.train import RunConfig, train

    calls = {"n": 0}
    real = maisac.sac.critic_loss

    def poisoned(qf1, qf2, y):
        calls["n"] += 1
        return real(qf1, qf2, y) * (float("nan") if calls["n"] > 16 else 1.0)  # epoch 3

    monkeypatch.setattr(maisac.sac, "critic_loss", poisoned)
    cfg = SACConfig(hidden=(8,), batch_size=4, steps_per_epoch=8, learning_starts=0, epochs=5)
    run = RunConfig(out_dir=str(tmp_path), checkpoint_every=2)
    with pytest.raises(TrainingDiverged, match=r"epoch 3: .*checkpoint.pt \(epoch 2\)") as exc:
        train(gym.make("Pendulum-v1"), cfg, run)
    again = pickle.loads(pickle.dumps(exc.value))  # a reproduce worker can send it back
    assert str(again) == str(exc.value) and again.epoch == 3


# ----------------------------------------------------------------------------- CLI input
@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["train", *PENDULUM, "--out", "{file}/sub"], ["--out", "is a file"]),
        (["train", *PENDULUM, "--out", "/proc/maisac-x"], ["--out", "/proc/maisac-x"]),
        (["train", "--profile", "smoke", "--scenario", "/nonexistent.json"], ["--scenario"]),
        (["train", "--profile", "smoke", "--scenario", "{file}"], ["--scenario", "not JSON"]),
        (["train", "--env", "Foo-v9"], ["--env", "Foo-v9"]),
        (["train", "--env", "CartPole-v1"], ["--env", "Box action space"]),
        (["train", *PENDULUM, "--hp", "hidden=abc"], ["--hp", "hidden"]),
        (["train", *PENDULUM, "--device", "banana"], ["--device", "banana"]),
        (["train", *PENDULUM, "--device", "cuda:99"], ["--device", "not available"]),
        (["train", "--profile", "smoke", "--env-device", "banana"], ["--env-device", "banana"]),
        (["train", *PENDULUM, "--env-device", "cuda:99"], ["--env-device", "not available"]),
        (["train", *PENDULUM, "--epochs", "0"], ["--epochs"]),
        (["train", *PENDULUM, "--seed", "-1"], ["--seed"]),
        (["train", *PENDULUM, "--threads", "0"], ["--threads"]),
        (["train", *PENDULUM, "--eval-episodes", "0"], ["--eval-episodes"]),
        (["train", *PENDULUM, "--checkpoint-every", "-1"], ["--checkpoint-every"]),
        (["train", "--profile", "smoke", "--set", "gamma_thr_db=1e4"], ["gamma_thr_db"]),
        (["train", "--profile", "smoke", "--set", "n_uav=2000"], ["n_uav", "100"]),
        (["train", "--profile", "smoke", "--set", "nonsense=1"], ["nonsense"]),
        (["evaluate", "{run}", "--threads", "0"], ["--threads"]),
        (["evaluate", "{run}", "--device", "banana"], ["--device", "banana"]),
        (["evaluate", "{run}", "--seed", "-1"], ["--seed"]),
        (["evaluate", "{run}", "--episodes", "0"], ["--episodes"]),
        (["evaluate", "{run}", "--episodes", "-2"], ["--episodes"]),
        (["evaluate", "{run}", "--set", "n_antennas=8"], ["--set", "observations", "397"]),
        (["evaluate", "{run}", "--set", "carrier_hz=1e-300"], ["--set", "carrier_hz"]),
        (["evaluate", "{file}"], ["not a maisac checkpoint"]),
        (["reproduce", "fig4", "--profile", "smoke", "--jobs", "0"], ["--jobs"]),
        (["reproduce", "fig4", "--profile", "smoke", "--device", "banana"], ["--device", "banana"]),
        (
            ["reproduce", "fig4", "--profile", "smoke", "--backend", "ray", "--device", "meta"],
            ["--device", "local"],
        ),
        (["reproduce", "fig4", "--profile", "smoke", "--jobs", "-3"], ["--jobs"]),
        (["reproduce", "fig4", "--profile", "smoke", "--set", "p_max_dbm=1e4"], ["p_max_dbm"]),
        (["reproduce", "fig4", "--profile", "smoke", "--out", "{file}/x"], ["--out", "is a file"]),
        (["demo", "--epochs", "0"], ["--epochs"]),
        (["demo", "--set", "noise_dbm=-1e4", "--out", "{tmp}/d"], ["noise_dbm"]),
    ],
)
def test_bad_command_line_input_is_a_clear_error(maisac_run, tmp_path, monkeypatch, argv, words):
    monkeypatch.chdir(tmp_path)  # a command that wrongly succeeded would write here, not in tests/
    afile = tmp_path / "afile"
    afile.write_text("not a folder, not JSON\n")
    argv = [a.format(file=afile, run=maisac_run, tmp=tmp_path) for a in argv]
    refused(argv, *words, folder=maisac_run)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]  # nothing made


@pytest.mark.parametrize("bad", ["record", "json"])
def test_evaluate_prints_the_results_before_a_write_that_fails(maisac_run, tmp_path, bad):
    target = tmp_path / "afile"
    target.write_text("")
    path = target / ("x.rrd" if bad == "record" else "x.json")
    rc, out, err = run_cli(["evaluate", maisac_run, "--episodes", "1", f"--{bad}", path])
    assert rc == 2 and f"--{bad}" in err and "Traceback" not in err
    assert json.loads(out)["sac"]["episodes"] == 1  # the results are there all the same


def test_json_output_is_standard_json(pendulum_run, tmp_path):
    """Pendulum reports no sum rate: null, not a bare NaN; the file is what was printed."""
    report = tmp_path / "r.json"
    rc, out, err = run_cli(["evaluate", pendulum_run, "--episodes", "1", "--json", report])
    assert rc == 0, err

    def no_constants(name):
        raise AssertionError(f"non-standard JSON constant {name}")

    data = json.loads(report.read_text(), parse_constant=no_constants)
    assert data == json.loads(out, parse_constant=no_constants)
    assert data["sac"]["mean_sum_rate_mbps"] is None
    rc, out, _ = run_cli(["train", "--out", pendulum_run, "--resume", "--epochs", "4", "--quiet"])
    assert json.loads(out, parse_constant=no_constants)["last_epoch"]["mean_sum_rate_mbps"] is None
    with pytest.raises(ValueError, match=r"sac\.mean_return is nan"):
        to_json({"sac": {"mean_return": float("nan")}}, missing=("mean_sum_rate_mbps",))
    with pytest.raises(ValueError, match=r"x\[1\] is inf"):
        to_json({"x": [1.0, float("inf")]}, missing=True)


def test_version(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    import maisac

    assert capsys.readouterr().out.strip() == f"maisac {maisac.__version__}"


# ----------------------------------------------------------------------------- profiles
def test_reproduce_refuses_a_run_folder_of_another_profile_meaning(tmp_path):
    """A run made when a profile meant something else (here: 3 epochs in a smoke folder) is
    neither reused nor extended; the error names the folder and the difference."""
    from maisac.experiments import reproduce

    reproduce("fig4", "smoke", [0], tmp_path, jobs=1)
    run_dir = tmp_path / "runs" / "smoke" / "sac-proposed-seed0"
    for name, key in (("eval.json", None), ("run.json", "hyperparameters")):
        data = json.loads((run_dir / name).read_text())
        (data[key] if key else data)["epochs"] = 3
        (run_dir / name).write_text(json.dumps(data))
    before = snapshot(run_dir)
    with pytest.raises(ValueError, match="holds a run of other settings") as exc:
        reproduce("fig4", "smoke", [0], tmp_path, jobs=1)
    assert "sac-proposed-seed0" in str(exc.value) and "epochs: run 3, profile 2" in str(exc.value)
    assert snapshot(run_dir) == before


def _metric_rows(folder: Path) -> list[dict[str, str]]:
    with open(folder / "metrics.csv", newline="") as fh:
        return [{k: v for k, v in r.items() if not k.endswith("_s")} for r in csv.DictReader(fh)]


@pytest.mark.parametrize("cut", [1, 2, 7, 20])
def test_a_metrics_row_cut_in_mid_write_is_mended_from_the_checkpoint(tmp_path, cut):
    """The last row of metrics.csv loses its line ending and some characters (a kill in
    mid-write; ``truncate -s -N``): the resume takes the row back from the checkpoint, so the
    epochs read 1 .. 4 once each and every row equals an uninterrupted run's (the row of epoch 3
    was never glued to epoch 4's)."""
    straight = tmp_path / "straight"
    assert run_cli(["train", *PENDULUM, "--epochs", "4", "--out", straight])[0] == 0
    cut_run = tmp_path / "cut"
    assert run_cli(["train", *PENDULUM, "--epochs", "3", "--out", cut_run])[0] == 0
    path = cut_run / "metrics.csv"
    data = path.read_bytes()
    path.write_bytes(data[:-cut])
    rc, _, err = run_cli(["train", "--out", cut_run, "--resume", "--epochs", "4", "--quiet"])
    assert rc == 0, err
    assert epochs_of(cut_run) == [1, 2, 3, 4]
    assert _metric_rows(cut_run) == _metric_rows(straight)
    assert path.read_bytes().startswith(data)


def test_a_cut_row_without_the_checkpoints_copy_is_refused_naming_the_line(tmp_path):
    """A checkpoint from before it kept its row's copy cannot mend a cut row: refused."""
    out = tmp_path / "run"
    assert run_cli(["train", *PENDULUM, "--epochs", "3", "--out", out])[0] == 0
    state = load_checkpoint(out / CHECKPOINT_NAME)
    del state["metrics_row"]
    from maisac.checkpoint import save_checkpoint

    save_checkpoint(out / CHECKPOINT_NAME, state)
    path = out / "metrics.csv"
    path.write_bytes(path.read_bytes()[:-7])
    rc, _, err = run_cli(["train", "--out", out, "--resume", "--epochs", "4", "--quiet"])
    assert rc != 0 and "metrics.csv, line 4" in err and "cut in mid-write" in err


def test_train_refuses_a_non_empty_folder_that_holds_no_run(tmp_path):
    """A figure's output folder (files, no run) is refused before any work, naming the folder
    and its files; --force on a real run keeps the files that are not the run's."""
    other = tmp_path / "figure"
    other.mkdir()
    (other / "fig2.csv").write_text("a,b\n")
    before = snapshot(other)
    rc, _, err = run_cli(["train", *PENDULUM, "--out", other])
    assert rc == 2 and "is not empty and holds no run (fig2.csv)" in err
    assert snapshot(other) == before
    run = tmp_path / "run"
    assert run_cli(["train", *PENDULUM, "--out", run])[0] == 0
    (run / "notes.txt").write_text("mine\n")
    assert run_cli(["train", *PENDULUM, "--out", run, "--force"])[0] == 0
    assert (run / "notes.txt").read_text() == "mine\n"


def test_a_run_from_before_presets_and_removed_options_resumes_or_is_refused_by_name(tmp_path):
    """A maisac run written before this version (no preset in run.json or its checkpoint, the
    removed collect_batched=true) resumes; one whose removed setting the code no longer runs
    (collect_batched=false with four episodes an epoch) is refused naming run.json and the
    field."""
    from maisac.checkpoint import save_checkpoint

    out = tmp_path / "old"
    smoke = ["--profile", "smoke", "--eval-every", "0", "--quiet"]
    assert run_cli(["train", *smoke, "--out", out])[0] == 0

    def make_old(batched: bool) -> None:
        data = json.loads((out / "run.json").read_text())
        data.pop("preset", None)
        data["hyperparameters"]["collect_batched"] = batched
        (out / "run.json").write_text(json.dumps(data))
        state = load_checkpoint(out / CHECKPOINT_NAME)
        state["meta"].pop("preset", None)
        state["meta"]["hyperparameters"]["collect_batched"] = batched
        save_checkpoint(out / CHECKPOINT_NAME, state)

    make_old(True)
    rc, _, err = run_cli(["train", "--out", out, "--resume", "--epochs", "3", "--quiet"])
    assert rc == 0, err
    assert epochs_of(out) == [1, 2, 3]
    make_old(False)
    rc, _, err = run_cli(["train", "--out", out, "--resume", "--epochs", "4", "--quiet"])
    assert rc == 2 and "run.json: hyperparameters: collect_batched: False was removed" in err


def test_reproduce_reads_an_older_versions_run_and_refuses_a_removed_setting(tmp_path):
    """A figure's run written before the removals (its hyperparameters hold collect_batched) is
    reused where the saved value is what the code does now; a run played one by one is
    refused, naming the removed setting, and left as it is."""
    from maisac.experiments import reproduce

    reproduce("fig4", "smoke", [0], tmp_path, jobs=1)
    run_dir = tmp_path / "runs" / "smoke" / "sac-proposed-seed0"

    def set_batched(value: bool) -> None:
        for name in ("eval.json", "run.json"):
            data = json.loads((run_dir / name).read_text())
            if isinstance(data.get("hyperparameters"), dict):
                data["hyperparameters"]["collect_batched"] = value
            (run_dir / name).write_text(json.dumps(data))

    set_batched(True)
    reproduce("fig4", "smoke", [0], tmp_path, jobs=1)  # reused: no error
    set_batched(False)
    before = snapshot(run_dir)
    with pytest.raises(ValueError, match="holds a setting this version removed") as exc:
        reproduce("fig4", "smoke", [0], tmp_path, jobs=1)
    assert "collect_batched: False was removed" in str(exc.value)
    assert snapshot(run_dir) == before


# ----------------------------------------------------------------------------- issue 33
SIGNAL_EPOCHS = 12
SIGNAL_RUN = ["train", "--profile", "smoke", "--set", "episode_slots=20", "--quiet"]
SIGNAL_RUN += ["--epochs", str(SIGNAL_EPOCHS)]  # about 0.4 s an epoch


def same_state(a, b, where="") -> list[str]:
    """Where two checkpoint payloads (nested dicts, lists, tensors) differ; [] if nowhere."""
    import torch

    if isinstance(a, dict) and isinstance(b, dict):
        if set(a) != set(b):
            return [f"{where}: keys {sorted(set(a) ^ set(b))}"]
        return [d for k in a for d in same_state(a[k], b[k], f"{where}.{k}")]
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        if len(a) != len(b):
            return [f"{where}: lengths {len(a)}, {len(b)}"]
        pairs = enumerate(zip(a, b, strict=True))
        return [d for i, (x, y) in pairs for d in same_state(x, y, f"{where}[{i}]")]
    if isinstance(a, torch.Tensor) and isinstance(b, torch.Tensor):
        return [] if torch.equal(a, b) else [where]
    return [] if a == b else [where]


def assert_same_run(folder: Path, reference: Path) -> None:
    """The two run folders end alike: metrics.csv (its wall-clock columns aside) and every
    learned value and optimiser and RNG state of the agent in checkpoint.pt."""
    assert _metric_rows(folder) == _metric_rows(reference)
    mine = load_checkpoint(folder / CHECKPOINT_NAME, buffer_rows=False)
    theirs = load_checkpoint(reference / CHECKPOINT_NAME, buffer_rows=False)
    assert mine["epoch"] == theirs["epoch"]
    assert same_state(mine["agent"], theirs["agent"]) == []


@pytest.fixture(scope="module")
def straight_run(tmp_path_factory):
    """An uninterrupted smoke run of SIGNAL_EPOCHS epochs (seed 0), the reference."""
    out = tmp_path_factory.mktemp("straight") / "run"
    rc, _, err = run_cli([*SIGNAL_RUN, "--out", out])
    assert rc == 0, err
    return out


def _train_process(out: Path, *extra: str, wait_for: str = "metrics.csv") -> subprocess.Popen:
    """`maisac train` of SIGNAL_RUN in a process of its own (SIGINT as in a terminal: see
    `_reproduce_with_two_workers`), once its first epoch's row is in metrics.csv (``wait_for``
    checkpoint.pt: once its first checkpoint is written)."""
    sigint = lambda: signal.signal(signal.SIGINT, signal.SIG_DFL)  # noqa: E731
    cmd = [sys.executable, "-m", "maisac.cli", *SIGNAL_RUN, "--out", str(out), *extra]
    p = subprocess.Popen(
        cmd, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True, preexec_fn=sigint,
    )  # fmt: skip
    if wait_for == CHECKPOINT_NAME:
        _wait_for(lambda: (out / CHECKPOINT_NAME).is_file(), "the first checkpoint", p)
    else:
        rows = lambda: (out / "metrics.csv").is_file() and len(epochs_of(out)) >= 1  # noqa: E731
        _wait_for(rows, "the first epoch's row", p)
    return p


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_a_signal_to_train_writes_the_epochs_checkpoint_and_the_resume_equals_a_straight_run(
    tmp_path, straight_run, signum
):
    """SIGTERM or SIGINT to `maisac train` after its first epoch (with --checkpoint-every 10 no
    checkpoint is due before epoch 10): it finishes the epoch in progress, writes its
    checkpoint, says so and exits 128 + the signal (143, 130). metrics.csv then holds the
    checkpoint's epochs, a resume to them trains nothing, and a resume to the end equals the
    uninterrupted run: metrics.csv and the agent's parameters, optimisers and RNG."""
    out = tmp_path / "S"
    p = _train_process(out)
    try:
        p.send_signal(signum)
        _, err = p.communicate(timeout=90)
    finally:
        _kill_session(p)
    assert p.returncode == 128 + signum, err
    assert "Traceback" not in err
    done = load_checkpoint(out / CHECKPOINT_NAME, buffer_rows=False)["epoch"]
    assert 1 <= done < SIGNAL_EPOCHS
    assert epochs_of(out) == list(range(1, done + 1))
    name = signal.Signals(signum).name
    assert f"stopped by {name} after epoch {done} of {SIGNAL_EPOCHS}" in err, err
    assert "--resume" in err and f"exit status {128 + signum}" in err

    before = snapshot(out)
    rc, _, err = run_cli(["train", "--out", out, "--resume", "--epochs", done, "--quiet"])
    assert rc == 0 and "nothing to train" in err, err
    assert snapshot(out) == before

    rc, _, err = run_cli(["train", "--out", out, "--resume", "--quiet"])
    assert rc == 0, err
    assert_same_run(out, straight_run)


def test_a_second_signal_stops_train_at_once_and_loses_no_checkpoint(tmp_path, straight_run):
    """Two SIGTERMs: the second stops `maisac train` at once (exit status 143, "interrupted");
    the checkpoints it wrote before are whole, and the run resumes to equal the straight one."""
    out = tmp_path / "T"
    p = _train_process(out, "--checkpoint-every", "1", wait_for=CHECKPOINT_NAME)
    try:
        p.send_signal(signal.SIGTERM)
        first = p.stderr.readline()  # (a signal sent again before this one is handled is lost)
        assert "finishing the epoch in progress" in first, first
        p.send_signal(signal.SIGTERM)
        _, err = p.communicate(timeout=90)
    finally:
        _kill_session(p)
    assert p.returncode == 143, err
    assert "interrupted (SIGTERM)" in err and "Traceback" not in err
    assert "stopped by" not in err  # it did not wait for the epoch to end
    done = load_checkpoint(out / CHECKPOINT_NAME, buffer_rows=False)["epoch"]
    assert 1 <= done < SIGNAL_EPOCHS
    rc, _, err = run_cli(["train", "--out", out, "--resume", "--quiet"])
    assert rc == 0, err
    assert_same_run(out, straight_run)


def test_training_diverged_crosses_a_process_boundary_with_its_message():
    """`TrainingDiverged` (what a reproduce worker raises on a NaN) keeps its message and fields
    through pickle (every protocol) and through a real spawned worker process of
    `maisac.pool.task_results`, raised there by the training loop's own check."""
    import math

    import numpy as np

    from maisac.collect import check_step
    from maisac.pool import task_results

    detail = "update 2/5; the last good checkpoint is runs/x/checkpoint.pt (epoch 2)"
    exc = TrainingDiverged(3, "critic_loss", float("inf"), detail)
    for protocol in range(pickle.HIGHEST_PROTOCOL + 1):
        again = pickle.loads(pickle.dumps(exc, protocol=protocol))
        assert type(again) is TrainingDiverged and str(again) == str(exc)
        fields = (again.epoch, again.name, again.value, again.detail)
        assert fields == (3, "critic_loss", float("inf"), detail)

    with pytest.raises(TrainingDiverged) as caught:
        with task_results(check_step, [(float("nan"), np.zeros(3), 7, 12)], jobs=2) as results:
            list(results)
    got = caught.value
    message = "training diverged at epoch 7: reward is nan (not finite); environment step 12"
    assert str(got) == message
    assert (got.epoch, got.name, got.detail) == (7, "reward", "environment step 12")
    assert math.isnan(got.value)


def _files(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in folder.iterdir()}


@pytest.mark.parametrize("earlier", [False, True], ids=["new", "over an earlier file"])
def test_evaluate_json_is_written_whole_or_not_at_all(maisac_run, tmp_path, monkeypatch, earlier):
    """The disk fills in the middle of writing `maisac evaluate --json FILE`: the command
    prints its results, names --json and FILE, exits 2, and leaves no partial FILE (an earlier
    FILE keeps its content) and no temporary file beside it."""
    import maisac.runfolder as runfolder

    report = tmp_path / "report.json"
    if earlier:
        report.write_text('{"earlier": true}\n')
    before = _files(tmp_path)

    class HalfWritten:
        def __init__(self, fh):
            self.fh = fh

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.fh.close()

        def write(self, text):
            self.fh.write(text[: len(text) // 2])
            self.fh.flush()
            raise OSError(28, "No space left on device")

        def __getattr__(self, name):
            return getattr(self.fh, name)

    half_open = lambda *a, **k: HalfWritten(open(*a, **k))  # noqa: E731
    monkeypatch.setattr(runfolder, "open", half_open, raising=False)
    rc, out, err = run_cli(["evaluate", maisac_run, "--episodes", "1", "--json", report])
    assert rc == 2 and f"--json: cannot write {report}: No space left on device" in err, err
    assert json.loads(out)["sac"]["episodes"] == 1  # the results are printed all the same
    assert _files(tmp_path) == before


def test_evaluate_json_is_synced_in_its_folder_before_it_replaces_the_file(
    maisac_run, tmp_path, monkeypatch
):
    """`--json FILE` goes to a temporary file in FILE's folder, which is synced (os.fsync)
    before os.replace puts it in FILE's place: a power cut leaves the old FILE or the whole new
    one."""
    events = []
    real_fsync, real_replace = os.fsync, os.replace

    def fsync(fd):
        events.append(("fsync", os.readlink(f"/proc/self/fd/{fd}")))
        return real_fsync(fd)

    def replace(src, dst):
        events.append(("replace", str(src), str(dst)))
        return real_replace(src, dst)

    monkeypatch.setattr(os, "fsync", fsync)
    monkeypatch.setattr(os, "replace", replace)
    report = tmp_path / "report.json"
    rc, out, err = run_cli(["evaluate", maisac_run, "--episodes", "1", "--json", report])
    assert rc == 0, err
    moves = [e for e in events if e[0] == "replace" and e[2] == str(report)]
    assert len(moves) == 1
    tmp = moves[0][1]
    assert Path(tmp).parent == tmp_path and Path(tmp) != report
    assert ("fsync", tmp) in events[: events.index(moves[0])]  # synced before the rename
    assert json.loads(report.read_text()) == json.loads(out)


# a run stopped at epoch 2 (its checkpoint), the torn-write test's starting point, and the same
# run uninterrupted to epoch 3
TORN = ["train", "--profile", "smoke", "--eval-every", "0", "--checkpoint-every", "1", "--quiet"]


@pytest.fixture(scope="module")
def torn_runs(tmp_path_factory):
    """(base, ahead, straight): a run checkpointed at epoch 2; the same with epoch 3's row in
    metrics.csv too (a run stopped between writing that row and its checkpoint); the run done
    to epoch 3 without a stop."""
    root = tmp_path_factory.mktemp("torn")
    for name, epochs in (("base", 2), ("straight", 3)):
        rc, _, err = run_cli([*TORN, "--epochs", epochs, "--out", root / name])
        assert rc == 0, err
    shutil.copytree(root / "base", root / "ahead")
    row_3 = (root / "straight" / "metrics.csv").read_bytes().splitlines(keepends=True)[-1]
    with open(root / "ahead" / "metrics.csv", "ab") as fh:
        fh.write(row_3)
    return root / "base", root / "ahead", root / "straight"


def cut_offsets(data: bytes, at_least: int = 20) -> list[int]:
    """Lengths to cut ``data`` to (each < len(data)): nothing left, the first byte only, the last
    one or two bytes gone, the middle, both sides of line ends and field separators (a row or
    a JSON line in mid-write), then evenly spaced ones up to ``at_least`` offsets."""
    n = len(data)
    special = {0, 1, n - 1, n - 2, n // 2}
    seps = [i for i, b in enumerate(data) if b in b"\n,:"] if b"\0" not in data[:64] else []
    marks = sorted({j for i in seps for j in (i, i + 1)} - special)
    step = max(1, len(marks) // 24)
    chosen = special | set(marks[::step])
    k = 1
    while len({c for c in chosen if 0 <= c < n}) < min(at_least, n):
        chosen |= {n * i // (at_least + k) for i in range(at_least + k)}
        k += 1
    return sorted(c for c in chosen if 0 <= c < n)


def test_a_torn_write_of_any_run_file_is_refused_by_name_or_resumes_exactly(torn_runs, tmp_path):
    """Every file a training run writes (found in the folder, not listed: metrics.csv, run.json,
    scenario.json, checkpoint.pt, each buffer chunk, the lock) cut short at 20 or more places,
    one at a time, on a copy of a run checkpointed at epoch 2 of 3: `--resume --epochs 3`
    either refuses with a message naming that file and leaves the folder as it was, or ends
    equal to the uninterrupted 3-epoch run (metrics.csv without wall-clock columns, the agent's
    every tensor). The checksummed files (checkpoint.pt, the chunks) are always refused; the
    lock's content never matters. The tally is docs/reliability.md's."""
    base, ahead, straight = torn_runs
    files = sorted(str(p.relative_to(base)) for p in base.rglob("*") if p.is_file())
    kinds = {f if "/" not in f else f.split("/")[0] + "/chunk" for f in files}
    assert kinds == {"run.json", "scenario.json", "metrics.csv", CHECKPOINT_NAME, LOCK_NAME,
                     "checkpoint.buffer/chunk"}, files  # fmt: skip
    tally: dict[str, dict[str, int]] = {}
    for folder, name in [*((base, f) for f in files), (ahead, "metrics.csv")]:
        label = name if folder == base else f"{name} (a row past the checkpoint)"
        data = (folder / name).read_bytes()
        offsets = cut_offsets(data)
        assert len(offsets) >= 20, (label, len(data))
        counts = tally.setdefault(label, {"refused": 0, "identical": 0})
        for offset in offsets:
            run = tmp_path / f"cut-{len(list(tmp_path.iterdir()))}"
            shutil.copytree(folder, run)
            (run / name).write_bytes(data[:offset])
            before = snapshot(run)
            rc, _, err = run_cli(["train", "--out", run, "--resume", "--epochs", "3", "--quiet"])
            where = f"{label} cut to {offset} of {len(data)} bytes"
            if rc == 0:
                try:
                    assert_same_run(run, straight)
                except AssertionError as exc:
                    raise AssertionError(f"{where}: resumed, but not to the straight run") from exc
                counts["identical"] += 1
            else:
                assert rc == 2 and "Traceback" not in err, (where, err)
                assert str(run / name) in err, (where, err)
                assert snapshot(run) == before, where
                counts["refused"] += 1
            shutil.rmtree(run)
    print("\ntorn writes:", json.dumps(tally, indent=1))
    chunks = [f for f in files if f.startswith("checkpoint.buffer/")]
    for name in (CHECKPOINT_NAME, *chunks):
        assert tally[name]["identical"] == 0, name
    assert tally[LOCK_NAME]["refused"] == 0


def test_a_checkpoint_is_synced_after_the_metrics_rows_it_stands_for(tmp_path, monkeypatch):
    """Durability: before each checkpoint.pt is renamed into place, metrics.csv has been synced
    since its last row was written; run.json and scenario.json are synced, and so is the folder
    after each checkpoint's rename. (A power cut can then lose the checkpoint but never keep a
    checkpoint whose epochs' rows are gone.)"""
    from maisac.metrics import MetricsWriter

    events = []
    real_fsync, real_replace, real_write = os.fsync, os.replace, MetricsWriter.write

    def fsync(fd):
        events.append(("fsync", os.readlink(f"/proc/self/fd/{fd}")))
        return real_fsync(fd)

    def replace(src, dst):
        events.append(("replace", str(dst)))
        return real_replace(src, dst)

    def write(self, row):
        events.append(("row", str(self.path)))
        return real_write(self, row)

    monkeypatch.setattr(os, "fsync", fsync)
    monkeypatch.setattr(os, "replace", replace)
    monkeypatch.setattr(MetricsWriter, "write", write)
    out = tmp_path / "run"
    rc, _, err = run_cli([*TORN, "--epochs", "3", "--out", out])
    assert rc == 0, err
    metrics, ckpt = str(out / "metrics.csv"), str(out / CHECKPOINT_NAME)
    renames = [i for i, e in enumerate(events) if e == ("replace", ckpt)]
    assert len(renames) == 3  # one checkpoint an epoch
    for i in renames:
        last_row = max(j for j in range(i) if events[j] == ("row", metrics))
        assert ("fsync", metrics) in events[last_row:i], "checkpoint before its row was synced"
        assert events[i + 1] == ("fsync", str(out)), "the folder not synced after the rename"
    for name in ("run.json", "scenario.json"):
        move = events.index(("replace", str(out / name)))
        assert events[move - 1][0] == "fsync" and events[move + 1] == ("fsync", str(out)), name
