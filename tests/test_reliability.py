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
    monkeypatch.setattr(cli, "make_env", lambda spec: CrashAt(real(spec), 10 + 5))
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
        (["train", *PENDULUM, "--epochs", "0"], ["--epochs"]),
        (["train", *PENDULUM, "--seed", "-1"], ["--seed"]),
        (["train", *PENDULUM, "--threads", "0"], ["--threads"]),
        (["train", *PENDULUM, "--eval-episodes", "0"], ["--eval-episodes"]),
        (["train", *PENDULUM, "--checkpoint-every", "-1"], ["--checkpoint-every"]),
        (["train", "--profile", "smoke", "--set", "gamma_thr_db=1e4"], ["gamma_thr_db"]),
        (["train", "--profile", "smoke", "--set", "n_uav=2000"], ["n_uav", "100"]),
        (["train", "--profile", "smoke", "--set", "nonsense=1"], ["nonsense"]),
        (["evaluate", "{run}", "--threads", "0"], ["--threads"]),
        (["evaluate", "{run}", "--seed", "-1"], ["--seed"]),
        (["evaluate", "{run}", "--episodes", "0"], ["--episodes"]),
        (["evaluate", "{run}", "--episodes", "-2"], ["--episodes"]),
        (["evaluate", "{run}", "--set", "n_antennas=8"], ["--set", "observations", "397"]),
        (["evaluate", "{run}", "--set", "carrier_hz=1e-300"], ["--set", "carrier_hz"]),
        (["evaluate", "{file}"], ["not a maisac checkpoint"]),
        (["reproduce", "fig4", "--profile", "smoke", "--jobs", "0"], ["--jobs"]),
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
