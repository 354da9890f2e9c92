"""``maisac reproduce ... --backend ray``: a figure's runs as Ray tasks, on a cluster or locally.

Each run still to do is one Ray task with one CPU (`experiments.run_one`, unchanged), scheduled on
whatever cluster ``ray.init(address=...)`` reaches; without an address, a local Ray instance on
this machine (``num_cpus`` = ``--jobs``, else every CPU). Ray is an optional extra
(``pip install "maisac[ray]"``) and this module is the only one that imports it.

Why plain tasks, not Ray Tune: a run already checkpoints itself into its own folder and resumes
from it (`maisac.train.train`, bit for bit), and a figure is a fixed list of independent runs, not
a search. A task's ``max_retries`` re-runs it when its worker process or node dies (a *system*
failure); the re-run finds the run folder's checkpoint and resumes from it, and `train` truncates
``metrics.csv`` to the checkpoint's epoch first, so no epoch is trained from zero twice and no row
is written twice. ``retry_exceptions=False``: an exception raised by the run itself (a bad
configuration, `TrainingDiverged`, a damaged checkpoint) is not retried; it is reported with the
run's name and the figure's other runs go on. Tune would add its own trial checkpoint syncing and
experiment state on top of the run folders, for nothing a fixed list of runs needs.

Storage: the runs' root (``--out``) must be a path that every node mounts at the same place (NFS
or any shared file system); the runs write it with ordinary file I/O (torch checkpoints, CSV),
which is why storage URIs (``s3://``...) are refused. It is checked before any work: one task on
every alive node reads a file the driver wrote there and writes one back. The driver writes the
figure's CSV, JSON and PNG from the run folders, as the local backend does.

Progress: every ``progress_every`` seconds, and when a run ends, one line on stderr with the runs
done, running, pending and failed, and an ETA from `maisac.plan` (the runs' own epoch rates from
their metrics.csv once they have them, the measured table before). A started task reports to a
small tracker actor (no CPU), which is how "running" is told from "pending" and how attempts are
counted.
"""

from __future__ import annotations

import os
import signal
import socket
import time
import uuid
from pathlib import Path
from typing import Any

from maisac.experiments import RunsFailed, RunSpec, run_one
from maisac.experiments import reproduce as _reproduce
from maisac.figures import run_root, variant_name
from maisac.pool import log

__all__ = ["reproduce", "run_on_ray", "run_figures", "check_out", "RunError", "KILL_ENV"]

KILL_ENV = "MAISAC_RAY_KILL_AT"
"""Fault injection for tests: ``NAME@EPOCH[,NAME@EPOCH...]`` (read by the driver) makes the task
of run NAME kill its own worker process (SIGKILL) at the end of epoch EPOCH, the first time only
(while the run has no checkpoint from an earlier attempt): a worker dying mid-run."""

DEFAULT_MAX_RETRIES = 3


def _ray():
    try:
        import ray
    except ImportError as exc:
        raise ValueError(
            '--backend ray needs Ray: pip install "maisac[ray]" (or pip install ray)'
        ) from exc
    return ray


def check_out(out: str | os.PathLike) -> None:
    """Refuse a runs' root that cannot be shared storage: a URI (``s3://``, ``gs://``...)."""
    text = os.fspath(out)
    if "://" in text:
        raise ValueError(
            f"--out {text!r}: the Ray backend needs a shared file system path that every node "
            "mounts at the same place (NFS, a cluster file system); runs write their checkpoints "
            "and metrics with ordinary file I/O, so storage URIs are not supported"
        )


def _probe(path: str, token: str) -> dict[str, Any]:
    """On one node: read the driver's token file under the runs' root and write one back."""
    host = socket.gethostname()
    try:
        seen = Path(path).read_text(encoding="utf-8")
        if seen != token:
            return {"host": host, "error": f"{path} holds another token"}
        back = Path(f"{path}.{host}.{os.getpid()}")
        back.write_text(token, encoding="utf-8")
        back.unlink()
    except OSError as exc:
        return {"host": host, "error": f"{type(exc).__name__}: {exc}"}
    return {"host": host, "error": None}


def _check_storage(ray, root: Path, timeout_s: float = 120.0) -> int:
    """Every alive node with CPUs can read and write ``root``; returns the number of nodes."""
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

    token = uuid.uuid4().hex
    probe = root / f".maisac-storage-check-{token}"
    probe.write_text(token, encoding="utf-8")
    try:
        nodes = [n for n in ray.nodes() if n.get("Alive") and n["Resources"].get("CPU", 0) > 0]
        task = ray.remote(num_cpus=0, max_retries=0)(_probe)
        refs = [
            task.options(
                scheduling_strategy=NodeAffinitySchedulingStrategy(n["NodeID"], soft=False)
            ).remote(str(probe), token)
            for n in nodes
        ]
        results = ray.get(refs, timeout=timeout_s)
    finally:
        probe.unlink(missing_ok=True)
    bad = [
        f"{n.get('NodeManagerAddress', '?')} ({r['host']}): {r['error']}"
        for n, r in zip(nodes, results, strict=True)
        if r["error"]
    ]
    if bad:
        raise ValueError(
            f"--out {root}: not shared storage, some nodes cannot read and write it at that "
            "path:\n  " + "\n  ".join(bad)
        )
    return len(nodes)


class RunError(RuntimeError):
    """A run's own exception, as ``"module.Type: message"``: every exception reaches the driver
    so, even one that does not pickle (Ray would report it as unserialisable)."""


class _Tracker:
    """Which runs' tasks have started, and how often (a retry starts again)."""

    def __init__(self) -> None:
        self.starts: dict[str, list[tuple[float, str, int]]] = {}

    def started(self, name: str, host: str, pid: int) -> None:
        self.starts.setdefault(name, []).append((time.time(), host, pid))

    def snapshot(self) -> dict[str, list[tuple[float, str, int]]]:
        return self.starts


def _run_task(
    spec: RunSpec,
    profile: str,
    root: str,
    scenario: dict[str, Any],
    hyperparameters: dict[str, Any],
    tracker: Any,
    kill_at: int | None,
) -> dict[str, Any]:
    """One run on a Ray worker: `run_one`, which resumes from the folder's checkpoint if any."""
    from maisac.allocator import keep_freed_memory

    keep_freed_memory()  # as the local workers' (maisac.pool)
    if tracker is not None:
        # not waited for: a task blocked in ray.get lends its CPU to another task meanwhile
        # (Ray's rule against deadlocks), which would run more runs at once than CPUs
        try:
            tracker.started.remote(spec.name, socket.gethostname(), os.getpid())
        except Exception:  # noqa: BLE001 - progress only; never fail a run for it
            pass
    callback = None
    run_dir = run_root(Path(root), profile, variant_name(scenario, hyperparameters)) / spec.name
    if kill_at is not None and not (run_dir / "checkpoint.pt").exists():

        def callback(epoch, row, agent):  # the test's worker death, the first attempt only
            if epoch == kill_at:
                os.kill(os.getpid(), signal.SIGKILL)

    try:
        return run_one(spec, profile, root, scenario, hyperparameters, callback=callback)
    except Exception as exc:  # the run's own failure: to the driver as text, whatever its type
        raise RunError(f"{type(exc).__module__}.{type(exc).__name__}: {exc}") from exc


def _kill_points() -> dict[str, int]:
    out: dict[str, int] = {}
    for item in filter(None, os.environ.get(KILL_ENV, "").split(",")):
        name, _, epoch = item.partition("@")
        out[name.strip()] = int(epoch)
    return out


def _describe(exc: BaseException) -> str:
    """The run's own error (a `RunError` in ``RayTaskError.cause``), or Ray's system error (a
    worker or node that died more often than ``max_retries``) in its first line."""
    cause = getattr(exc, "cause", None)
    if isinstance(cause, RunError):
        return str(cause)
    lines = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {lines[0] if lines else ''}"


def run_on_ray(
    fig: str,
    todo: list[RunSpec],
    profile: str,
    root: str | os.PathLike,
    scenario: dict[str, Any],
    hyperparameters: dict[str, Any],
    *,
    address: str | None = None,
    num_cpus: int | None = None,
    max_retries: int = DEFAULT_MAX_RETRIES,
    progress_every: float = 30.0,
    figs: list[str] | None = None,
) -> None:
    """Run ``todo`` (runs of figure ``fig``, or of figures ``figs`` with ``fig`` their label) as
    Ray tasks; raise `RunsFailed` naming the runs that failed after every other run has ended.
    Uses the Ray session already initialised in this process if there is one, else
    ``ray.init(address=address)`` (a new local instance of ``num_cpus`` CPUs when ``address`` is
    None), shut down again at the end."""
    from maisac.plan import hms, plan, seconds_left

    ray = _ray()
    root = Path(root).resolve()
    check_out(root)
    if max_retries < 0:
        raise ValueError(f"max_retries: must be >= 0, got {max_retries!r}")
    if address is not None and num_cpus is not None:
        raise ValueError("--jobs applies to a local Ray instance, not to --address")
    # the cost of each run (for the ETA); it builds every run's configuration, so a bad one is
    # refused here, before any work
    seeds = sorted({s.seed for s in todo})
    runs = plan(figs or [fig], profile, seeds, root, scenario, hyperparameters)
    estimates = {p.spec.name: p for p in runs}
    started_here = not ray.is_initialized()
    if started_here:
        if address is None:
            # "local": a new instance, never a cluster that RAY_ADDRESS or `ray start` left
            ray.init(address="local", num_cpus=num_cpus, include_dashboard=False)
        else:
            ray.init(address=address)
    try:
        nodes = _check_storage(ray, root)
        cpus = int(ray.cluster_resources().get("CPU", 1))
        log(f"{fig}: Ray, {nodes} node(s), {cpus} CPU(s); runs under {root}")
        tracker = _start_tracker(ray)
        task = ray.remote(num_cpus=1, max_retries=max_retries, retry_exceptions=False)(_run_task)
        kills = _kill_points()
        refs = {
            task.remote(
                s, profile, str(root), scenario, hyperparameters, tracker, kills.get(s.name)
            ): s
            for s in todo
        }
        _wait(ray, fig, refs, tracker, estimates, cpus, progress_every, hms, seconds_left)
    finally:
        if started_here:
            ray.shutdown()


def run_figures(
    figs: list[str],
    profile: str,
    seeds: list[int],
    out: str | os.PathLike,
    scenario: dict[str, Any] | None = None,
    hyperparameters: dict[str, Any] | None = None,
    **options: Any,
) -> None:
    """The distinct runs of several figures (``reproduce all``) as one batch of tasks, so that the
    cluster is not left idle while one figure's longest run ends before the next figure starts;
    `experiments.reproduce` then only collects each figure. ``options``: those of `run_on_ray`.
    Raises `RunsFailed` (labelled with the figures) naming the runs that failed."""
    from maisac.plan import plan

    scenario, hyperparameters = dict(scenario or {}), dict(hyperparameters or {})
    check_out(out)
    runs = plan(figs, profile, seeds, out, scenario, hyperparameters)  # checks every argument
    todo = [p.spec for p in runs if p.status != "done"]
    label = ",".join(figs)
    log(f"{label}: {len(runs)} distinct runs, {len(runs) - len(todo)} already done, on Ray")
    if todo:
        Path(out).mkdir(parents=True, exist_ok=True)
        run_on_ray(label, todo, profile, out, scenario, hyperparameters, figs=figs, **options)


def _start_tracker(ray):
    """The `_Tracker` actor, on the driver's node (no CPU), once it is up. The node affinity is
    hard: a soft one put it on another node about 1 time in 3 on a cluster whose head has no
    CPUs, and a tracker on a node that is lost takes every attempt count with it (a retried run
    then counted one attempt); an actor of no resources always fits the driver's node."""
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

    here = ray.get_runtime_context().get_node_id()
    tracker = (
        ray.remote(num_cpus=0)(_Tracker)
        .options(scheduling_strategy=NodeAffinitySchedulingStrategy(here, soft=False))
        .remote()
    )
    try:  # up before the first task reports to it: a call to an actor not yet up waits in
        # the caller, and would be lost with a worker that dies soon after
        ray.get(tracker.snapshot.remote(), timeout=60)
    except Exception:  # noqa: BLE001 - progress only
        pass
    return tracker


def _wait(ray, fig, refs, tracker, estimates, cpus, every, hms, seconds_left) -> None:
    """Collect the tasks' results as they end; a progress line every ``every`` seconds."""
    t0 = last = time.perf_counter()
    pending = dict(refs)
    done: list[str] = []
    failed: dict[str, str] = {}
    starts: dict[str, list] = {}
    n = len(refs)

    def attempts(name: str) -> int:
        return len(starts.get(name, ()))

    def poll(timeout: float = 10.0) -> None:
        nonlocal starts
        try:
            starts = ray.get(tracker.snapshot.remote(), timeout=timeout)
        except Exception:  # noqa: BLE001 - the tracker is for progress only
            pass

    def status() -> None:
        running = sum(attempts(s.name) > 0 for s in pending.values())
        left = [seconds_left(estimates[s.name]) for s in pending.values() if s.name in estimates]
        # the work left spread over the CPUs, but no sooner than the longest run left ends
        eta = max(sum(left) / max(min(cpus, len(left)), 1), max(left, default=0.0))
        log(
            f"{fig}: {len(done)} done, {running} running, {len(pending) - running} pending, "
            f"{len(failed)} failed (of {n}); {hms(time.perf_counter() - t0)} elapsed, "
            f"ETA {hms(eta)}"
        )

    poll()
    status()
    try:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=every)
            if ready:  # and every other one that has ended meanwhile
                rest = [r for r in pending if r not in ready]
                ready += ray.wait(rest, num_returns=len(rest), timeout=0)[0] if rest else []
                poll(60.0)  # the attempts reported with a result: worth a wait on a busy node
            for ref in ready:
                spec = pending.pop(ref)
                try:
                    rec = ray.get(ref)
                except ray.exceptions.RayError as exc:
                    failed[spec.name] = _describe(exc)
                    msg = f"FAILED, {failed[spec.name]}"
                else:
                    done.append(spec.name)
                    msg = f"{rec['mean_sum_rate_mbps']:.1f} Mbit/s"
                k = attempts(spec.name)
                tries = f", {k} attempts" if k > 1 else ""
                log(f"  [{len(done) + len(failed)}/{n}] {spec.name}: {msg}"
                     f" ({time.perf_counter() - t0:.0f} s{tries})")  # fmt: skip
            now = time.perf_counter()
            if not pending or now - last >= every:
                poll()
                status()
                last = now
    except BaseException:
        for ref in pending:  # Ctrl-C: stop the runs; they resume from their checkpoints later
            ray.cancel(ref, force=True)
        raise
    if failed:
        raise RunsFailed(fig, {k: (v, max(attempts(k), 1)) for k, v in failed.items()})


def reproduce(
    fig: str,
    profile: str,
    seeds=(0,),
    out: str | os.PathLike = "results",
    jobs: int | None = None,
    scenario: dict[str, Any] | None = None,
    hyperparameters: dict[str, Any] | None = None,
    *,
    address: str | None = None,
    max_retries: int | None = None,
    progress_every: float = 30.0,
) -> dict[str, Path]:
    """`maisac.experiments.reproduce` with the figure's runs as Ray tasks (`run_on_ray`): on the
    cluster at ``address``, else on a local Ray instance of ``jobs`` CPUs. A task whose worker
    dies is retried up to ``max_retries`` times (default 3) and resumes from its checkpoint; a
    run that raises is reported (`RunsFailed`, after the other runs) and not retried; a progress
    line every ``progress_every`` seconds. ``out`` must be storage every node mounts."""
    check_out(out)  # before any folder is made: a URI is not a path
    retries = DEFAULT_MAX_RETRIES if max_retries is None else max_retries

    def runner(fig_, todo, profile_, root, scenario_, hyperparameters_):
        run_on_ray(
            fig_, todo, profile_, root, scenario_, hyperparameters_, address=address,
            num_cpus=jobs, progress_every=progress_every, max_retries=retries,
        )  # fmt: skip

    runner.where = "Ray"
    return _reproduce(
        fig, profile, seeds, out, jobs=jobs, scenario=scenario,
        hyperparameters=hyperparameters, runner=runner,
    )  # fmt: skip
