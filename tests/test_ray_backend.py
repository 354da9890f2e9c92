"""``reproduce --backend ray`` on a local Ray instance of 2 CPUs, started and stopped here.

CI installs the ``ray`` extra (``.ci/run``), so these run there; without Ray they skip."""

from __future__ import annotations

import contextlib
import csv
import json
import os
import signal
import time
from pathlib import Path

import pytest

from maisac.experiments import RunsFailed, reproduce
from maisac.ray_backend import reproduce as reproduce_on_ray

ray = pytest.importorskip("ray")

TIMING = {"collect_s", "update_s", "wall_time_s", "eval_s"}


def read(path):
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def _init_local() -> None:
    ray.init(address="local", num_cpus=2, include_dashboard=False, object_store_memory=100 * 2**20)


@pytest.fixture(scope="module")
def local_ray():
    """A new local Ray instance of 2 CPUs for this module (never a cluster already running)."""
    if not ray.is_initialized():  # (the cluster test may have restarted it)
        _init_local()
    try:
        yield
    finally:
        ray.shutdown()


@pytest.fixture
def three_nodes():
    """A Ray cluster on this machine (`ray.cluster_utils.Cluster`): a head of no CPUs (the
    driver's node) and two worker nodes of one CPU each, so that two runs go one to each; node
    deaths are noticed within about a second. Yields (cluster, [worker nodes]). The module's
    local instance, if up, is stopped meanwhile and started again after."""
    from ray.cluster_utils import Cluster

    was_up = ray.is_initialized()
    if was_up:
        ray.shutdown()
    system = {"health_check_period_ms": 500, "health_check_failure_threshold": 2}
    cluster = Cluster(
        initialize_head=True,
        head_node_args={"num_cpus": 0, "include_dashboard": False, "_system_config": system,
                        "object_store_memory": 100 * 2**20},
    )  # fmt: skip
    try:
        workers = [cluster.add_node(num_cpus=1, object_store_memory=100 * 2**20) for _ in range(2)]
        ray.init(address=cluster.address)
        cluster.wait_for_nodes()
        yield cluster, workers
    finally:
        ray.shutdown()
        cluster.shutdown()
        if was_up:
            _init_local()


def _all_pids() -> list[int]:
    return [int(p.name) for p in Path("/proc").iterdir() if p.name.isdigit()]


def _parents(pid: int) -> list[int]:
    """pid's ancestors, nearest first (from /proc)."""
    out = []
    while pid > 1:
        try:
            stat = Path(f"/proc/{pid}/stat").read_text()
        except OSError:
            break
        pid = int(stat.rsplit(")", 1)[1].split()[1])
        out.append(pid)
    return out


def test_a_node_removed_mid_figure_retries_its_run_from_the_checkpoint(
    three_nodes, tmp_path, capfd
):
    """A three-node cluster runs fig4 (two 30-epoch smoke runs, checkpoints every 5 epochs), one
    run on each worker node. Once both runs have a checkpoint, the node of a run still training
    is removed: its raylet killed, and its worker processes with it, as when a machine is lost
    (left alone, a worker finishes its task without a raylet). Ray retries that run on the other
    node, which resumes it from its checkpoint (one resume, from after a checkpoint, in
    run.json), metrics.csv ends with every epoch once, and the figure equals the local
    backend's."""
    import threading

    from maisac.ray_backend import _start_tracker

    cluster, workers = three_nodes
    # the progress tracker lives on the driver's node, never on one that may go (a soft
    # affinity put it on a worker node 1 time in 3 here, and its loss lost the attempt counts)
    here = ray.get_runtime_context().get_node_id()
    for _ in range(4):  # (each costs a worker process's start)
        tracker = _start_tracker(ray)
        where = ray._private.state.actors(tracker._actor_id.hex())["Address"]["NodeID"]
        assert where == here
        ray.kill(tracker)
    hp = {"epochs": 30}
    out = tmp_path / "ray"
    removed: dict[str, object] = {}

    def remove_a_busy_node():
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline:
            ckpts = sorted(out.glob("runs/*/*/checkpoint.pt"))
            if len(ckpts) == 2:
                break
            time.sleep(0.05)
        else:
            removed["error"] = "no two checkpoints"
            return
        raylets = {w.all_processes["raylet"][0].process.pid: w for w in workers}
        for ckpt in ckpts:
            run = ckpt.parent
            if len(read(run / "metrics.csv")) >= hp["epochs"] - 3:
                continue  # nearly done: its node may be idle by the time it goes
            pid = json.loads((run / ".maisac.lock").read_text())["pid"]
            node = next((raylets[p] for p in _parents(pid) if p in raylets), None)
            if node is not None:
                removed["run"], removed["epoch"] = run.name, len(read(run / "metrics.csv"))
                raylet = node.all_processes["raylet"][0].process.pid
                on_node = [q for q in _all_pids() if raylet in _parents(q)]
                cluster.remove_node(node, allow_graceful=False)
                for q in on_node:  # as when the machine goes: its workers go with the raylet
                    with contextlib.suppress(ProcessLookupError):
                        os.kill(q, signal.SIGKILL)
                return
        removed["error"] = f"no run in progress on a worker node ({ckpts})"

    watcher = threading.Thread(target=remove_a_busy_node, daemon=True)
    watcher.start()
    got = reproduce_on_ray("fig4", "smoke", [0, 1], out, hyperparameters=hp, progress_every=5)
    watcher.join(timeout=60)
    assert "run" in removed, removed
    err = capfd.readouterr().err
    assert f"{removed['run']}: " in err and "2 attempts" in err, err

    ref = reproduce("fig4", "smoke", [0, 1], tmp_path / "local", jobs=1, hyperparameters=hp)
    assert read(got["csv"]) == read(ref["csv"])
    assert read(got["trajectory"]) == read(ref["trajectory"])
    strip = lambda rs: [{k: v for k, v in r.items() if k not in TIMING} for r in rs]  # noqa: E731
    for row in read(got["csv"]):
        run = out / row["run_dir"]
        rows = read(run / "metrics.csv")
        assert [int(r["epoch"]) for r in rows] == list(range(1, hp["epochs"] + 1))  # once each
        ref_rows = read(tmp_path / "local" / row["run_dir"] / "metrics.csv")
        assert strip(rows) == strip(ref_rows)
        resumes = json.loads((run / "run.json").read_text())["resumes"]
        if run.name == removed["run"]:  # from the checkpoint before the node went, not from 0
            assert [r["from_epoch"] for r in resumes] in ([e] for e in range(6, 31, 5))
            assert resumes[0]["from_epoch"] <= removed["epoch"] + 5
        else:
            assert resumes == []


def test_a_figure_on_ray_gives_the_local_backends_numbers(local_ray, tmp_path):
    """fig5 (one run of each learner) at the smoke profile: the same CSV files, field for field,
    as in-process runs with the same seed."""
    local = reproduce("fig5", "smoke", [0], tmp_path / "local", jobs=1)
    on_ray = reproduce_on_ray("fig5", "smoke", [0], tmp_path / "ray")
    for key in ("csv", "curves"):
        a, b = read(local[key]), read(on_ray[key])
        assert len(a) == len(b) > 0
        assert a == b, key
    assert on_ray["png"].stat().st_size > 10_000
    meta = json.loads(on_ray["json"].read_text())
    assert [r["run"] for r in meta["runs"]] == [
        "sac-proposed-seed0", "ddpg-proposed-seed0", "ppo-proposed-seed0", "cmaes-proposed-seed0",
    ]  # fmt: skip


def test_a_killed_worker_is_retried_and_resumes_from_its_checkpoint(local_ray, tmp_path, capfd):
    """The worker of a 7-epoch run dies (SIGKILL) at the end of epoch 6, after its checkpoint of
    epoch 5 and its metrics row of epoch 6. Ray retries the task; the retry resumes from epoch 5
    (not from zero), rewrites epoch 6 once, and ends on the uninterrupted run's numbers."""
    from maisac.ray_backend import KILL_ENV

    hp = {"epochs": 7}
    ref = reproduce("fig4", "smoke", [0], tmp_path / "local", jobs=1, hyperparameters=hp)
    capfd.readouterr()
    os.environ[KILL_ENV] = "sac-proposed-seed0@6"
    try:
        got = reproduce_on_ray("fig4", "smoke", [0], tmp_path / "ray", hyperparameters=hp)
    finally:
        del os.environ[KILL_ENV]
    err = capfd.readouterr().err
    assert "sac-proposed-seed0: " in err and "2 attempts" in err
    assert read(got["csv"]) == read(ref["csv"])
    assert read(got["trajectory"]) == read(ref["trajectory"])
    run = tmp_path / "ray" / read(got["csv"])[0]["run_dir"]
    resumes = json.loads((run / "run.json").read_text())["resumes"]
    assert [r["from_epoch"] for r in resumes] == [6]  # the checkpoint of epoch 5, once
    rows = read(run / "metrics.csv")
    ref_rows = read(tmp_path / "local" / read(ref["csv"])[0]["run_dir"] / "metrics.csv")
    assert [int(r["epoch"]) for r in rows] == list(range(1, 8))  # no duplicate row
    strip = lambda rs: [{k: v for k, v in r.items() if k not in TIMING} for r in rs]  # noqa: E731
    assert strip(rows) == strip(ref_rows)


def test_a_run_failing_by_itself_is_reported_not_retried(local_ray, tmp_path):
    """A diverging configuration raises in the worker: reported with the run's name and error
    after one attempt (application errors are not retried), and no figure file is written."""
    with pytest.raises(RunsFailed) as info:
        reproduce_on_ray("fig4", "smoke", [0], tmp_path, hyperparameters={"lr": 1e30})
    assert info.value.fig == "fig4"
    (error, attempts), = info.value.failures.values()  # fmt: skip
    assert list(info.value.failures) == ["sac-proposed-seed0"]
    assert attempts == 1
    assert "TrainingDiverged" in error and "sac-proposed-seed0 (1 attempt)" in str(info.value)
    assert not (tmp_path / "fig4.csv").exists()


def test_a_bad_configuration_is_refused_before_any_task(local_ray, tmp_path):
    with pytest.raises(ValueError, match="batch_size"):
        reproduce_on_ray("fig4", "smoke", [0], tmp_path, hyperparameters={"batch_size": 0})
    assert not (tmp_path / "runs").exists()


def test_storage_must_be_a_path(tmp_path, monkeypatch):
    """A storage URI is refused before anything is made (no ``s3:`` folder appears here)."""
    from maisac.ray_backend import _probe

    monkeypatch.chdir(tmp_path)
    with pytest.raises(ValueError, match="shared file system path"):
        reproduce_on_ray("fig4", "smoke", [0], "s3://bucket/results")
    assert list(tmp_path.iterdir()) == []
    # the per-node check: a node that sees another file, or none, is named
    probe = tmp_path / "probe"
    probe.write_text("abc")
    assert _probe(str(probe), "abc")["error"] is None
    assert "another token" in _probe(str(probe), "xyz")["error"]
    assert "FileNotFoundError" in _probe(str(tmp_path / "missing"), "abc")["error"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["probe"]


def test_backend_options_are_checked(tmp_path, capsys):
    from maisac.cli import main

    with pytest.raises(ValueError, match="runner"):
        reproduce("fig4", "smoke", [0], tmp_path, runner="slurm")
    argv = ["reproduce", "fig4", "--profile", "smoke", "--out", str(tmp_path)]
    for extra in (["--address", "auto"], ["--max-retries", "2"]):
        assert main([*argv, *extra]) == 2
        assert "--backend ray only" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main([*argv, "--backend", "slurm"])
    with pytest.raises(ValueError, match="--jobs"):
        reproduce_on_ray("fig4", "smoke", [0], tmp_path, jobs=2, address="auto")
    assert not (tmp_path / "runs").exists()


def test_reproduce_all_runs_every_figures_runs_as_one_batch(local_ray, tmp_path, capfd):
    """``maisac reproduce all --backend ray``: the distinct runs of the six figures are one batch
    of tasks (shared runs once), then each figure is only collected."""
    from maisac.cli import main
    from maisac.experiments import FIGURES, PROFILES, figure_runs, serving_run

    out = tmp_path / "results"
    argv = ["reproduce", "all", "--profile", "smoke", "--seeds", "0", "--out", str(out)]
    assert main([*argv, "--backend", "ray"]) == 0
    err = capfd.readouterr().err
    runs_of = lambda fig: {serving_run(s, PROFILES["smoke"]).name for s in figure_runs(fig, [0])}  # noqa: E731
    distinct = set().union(*(runs_of(f) for f in FIGURES))
    assert f"{','.join(sorted(FIGURES))}: {len(distinct)} distinct runs, 0 already done" in err
    for fig in FIGURES:
        n, rows = len(runs_of(fig)), len(figure_runs(fig, [0]))
        shared = f" ({rows - n} served by the same run of another scheme)" if rows > n else ""
        assert f"{fig}: {n} runs{shared}, {n} already done, on Ray" in err
        assert len(read(out / f"{fig}.csv")) == rows
    assert {p.name for p in (out / "runs" / "smoke").iterdir()} == distinct
