"""benchmarks/: every script and probe starts (its imports resolve, its --help prints), and
benchmarks/learning_curves.py: block means of a run folder (per episode) and the redraw from its
saved JSON."""

from __future__ import annotations

import csv
import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
SCRIPT = BENCHMARKS / "learning_curves.py"
SCRIPTS = sorted(p.relative_to(BENCHMARKS).as_posix() for p in BENCHMARKS.glob("**/*.py"))


@pytest.mark.parametrize("script", SCRIPTS)
def test_every_script_starts(script):
    done = subprocess.run(
        [sys.executable, str(BENCHMARKS / script), "--help"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert "usage:" in done.stdout


def test_the_probes_are_apart_and_the_removed_ones_gone():
    """One-off probes live in benchmarks/probes/ (their README keeps the deleted ones' numbers)."""
    assert {"probes/policy_parts.py", "probes/layout_generalisation.py"} <= set(SCRIPTS)
    for gone in ("critic_gradient", "power_shift", "power_split_ceiling"):
        assert not any(Path(s).stem == gone for s in SCRIPTS)
        assert f"{gone}.py" in (BENCHMARKS / "probes" / "README.md").read_text(encoding="utf-8")


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(SCRIPT), *args], capture_output=True, text=True, check=False
    )


def _folder(
    tmp_path: Path, name: str, returns: list[float], evals: dict[int, float], episodes: int = 1
) -> Path:
    folder = tmp_path / name
    folder.mkdir()
    with open(folder / "metrics.csv", "w", newline="", encoding="utf-8") as fh:
        fields = ["epoch", "cumulative_reward", "episodes", "eval_return"]
        w = csv.DictWriter(fh, fieldnames=fields)
        w.writeheader()
        for i, r in enumerate(returns, start=1):
            row = {"epoch": i, "cumulative_reward": r, "episodes": episodes}
            w.writerow({**row, "eval_return": evals.get(i, "")})
    return folder


@pytest.fixture(scope="module")
def saved(tmp_path_factory) -> tuple[Path, Path]:
    tmp = tmp_path_factory.mktemp("curves")
    folder = _folder(tmp, "a", [1.0, 3.0, 5.0, 7.0, 9.0], {2: 10.0, 4: 20.0, 5: 30.0})
    out = tmp / "first.png"
    done = _run(f"run a={folder}", "--block", "2", "--out", str(out))
    assert done.returncode == 0, done.stderr
    return tmp, out.with_suffix(".json")


def test_block_means_and_evaluations_by_hand(saved):
    _, file = saved
    run = json.loads(file.read_text())["runs"]["run a"]
    assert run["block_centres"] == [1.5, 3.5, 5.0]
    assert run["block_mean_return"] == [2.0, 6.0, 9.0]
    assert run["eval_epoch"] == [2, 4, 5] and run["eval_return"] == [10.0, 20.0, 30.0]
    assert run["epochs"] == 5


def test_redraw_from_json_keeps_the_numbers_and_renames(saved):
    tmp, file = saved
    new = _folder(tmp, "b", [0.0, 2.0], {2: 4.0})
    out = tmp / "second.png"
    done = _run(
        f"run b={new}", "--block", "2", "--from-json", f"old a={file}#run a", "--out", str(out)
    )
    assert done.returncode == 0, done.stderr
    runs = json.loads(out.with_suffix(".json").read_text())["runs"]
    assert list(runs) == ["old a", "run b"]
    assert runs["old a"] == json.loads(file.read_text())["runs"]["run a"]
    assert runs["run b"]["block_mean_return"] == [1.0]


def test_training_returns_are_per_episode(tmp_path):
    # an epoch of two episodes whose cumulative reward is 4 and 8: 2 and 4 per episode
    folder = _folder(tmp_path, "two", [4.0, 8.0], {}, episodes=2)
    out = tmp_path / "two.png"
    done = _run(f"two={folder}", "--block", "2", "--train-only", "--out", str(out))
    assert done.returncode == 0, done.stderr
    run = json.loads(out.with_suffix(".json").read_text())["runs"]["two"]
    assert run["block_mean_return"] == [3.0]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--block", "3", "--from-json", "run a={file}"], "holds blocks of 2 epochs, --block is 3"),
        (["--block", "2", "--from-json", "x={file}"], "has no run 'x'"),
        (
            ["--block", "2", "--from-json", "x={file}#run a", "--from-json", "x={file}#run a"],
            "given twice",
        ),
        (["--block", "2"], "at least one"),
    ],
)
def test_bad_input_names_the_argument(saved, args, message):
    tmp, file = saved
    done = _run(*[a.format(file=file) for a in args], "--out", str(tmp / "bad.png"))
    assert done.returncode != 0
    assert message in done.stderr


def _script(name: str):
    """A benchmark script imported as a module (not run)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(name, BENCHMARKS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_floors_count_products_by_hand(monkeypatch):
    """bench_env's product count: a complex product is 4 real multiplications and additions per
    complex one, a real product 1; elementwise work counts nothing. bench_sac counts an update
    with it."""
    import torch

    env = _script("bench_env")
    a = torch.randn(2, 3, 5, dtype=torch.complex128)
    b = torch.randn(2, 5, 7, dtype=torch.complex128)
    x, y = torch.randn(3, 5, dtype=torch.float64), torch.randn(5, 7, dtype=torch.float64)
    flops, in_complex = env.product_flops(lambda: (a @ b, x @ y, (x * 2).sum()))
    assert in_complex == 4 * 2 * (2 * 3 * 5 * 7)
    assert flops == in_complex + 2 * 3 * 5 * 7
    with torch.inference_mode():  # where matmul reaches the counter whole
        assert env.product_flops(lambda: (a @ b, x @ y)) == (flops, in_complex)
    assert env.product_rate(torch.float64, n=64, reps=2) > 0

    monkeypatch.syspath_prepend(str(BENCHMARKS))  # bench_sac imports bench_env, as when run
    sac = _script("bench_sac")

    class OneProduct:
        def run(self, n):
            for _ in range(n):
                torch.randn(4, 6) @ torch.randn(6, 5)

    assert sac.update_flops(OneProduct()) == 2 * 4 * 6 * 5


def _flight_model_probe():
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "flight_model_probe", BENCHMARKS / "probes" / "flight_model.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_flight_probe_variants_restore_what_they_change():
    """probes/flight_model.py's ascent variants patch the env and the beam reading only inside
    their block, even when the block raises."""
    from maisac import readings
    from maisac.env import ScenarioCore

    probe = _flight_model_probe()
    before = (ScenarioCore.ascent_velocity, readings.WmmseBeams.decode, readings.wmmse_beams)
    for hold in ("wmmse", "all"):
        with pytest.raises(RuntimeError, match="inside"):
            with probe._variant(hold, every=2, jitter=1.0):
                assert ScenarioCore.ascent_velocity is not before[0]
                changed = (readings.WmmseBeams.decode, readings.wmmse_beams)
                assert changed != before[1:]
                raise RuntimeError("inside")
        assert (
            ScenarioCore.ascent_velocity,
            readings.WmmseBeams.decode,
            readings.wmmse_beams,
        ) == before


def test_the_flight_probe_geometry_holds_no_channel_phase():
    """The geometry features are finite, one row a copy, and do not change with the antenna
    layout (they hold where things are, not the channels' phases)."""
    import torch

    from maisac.config import ScenarioConfig
    from maisac.env import MAISACVectorEnv

    probe = _flight_model_probe()
    env = MAISACVectorEnv(2, ScenarioConfig())
    env.reset(seed=3)
    env.step(env.heuristic_action())
    core = env.core
    x = probe._geometry_features(core)
    assert x.shape[0] == 2 and torch.isfinite(x).all()
    core.state = dataclasses.replace(core.state, r=core.state.r + 0.01)
    assert torch.equal(probe._geometry_features(core), x)


def test_the_flight_probe_truncated_gradient_keeps_the_value_and_restores():
    """``--grad-iters K``: the same beams and powers as `wmmse_beams` (the earlier iterations
    only leave the autograd graph), a gradient in the channel that differs from the full one,
    and the reading's function restored after the block."""
    import numpy as np
    import torch

    from maisac import readings
    from maisac.channel import wmmse_beams

    probe = _flight_model_probe()
    rng = np.random.default_rng(0)
    shape = (2, 3, 4)
    h = torch.tensor(rng.normal(size=shape) + 1j * rng.normal(size=shape)) * 1e-4
    v0 = torch.tensor(rng.normal(size=shape) + 1j * rng.normal(size=shape))
    alpha = torch.tensor([[1.0, 0.0, 1.0], [0.0, 1.0, 0.0]], dtype=torch.float64)
    budget = torch.tensor([1.0, 0.5], dtype=torch.float64)
    weight = torch.tensor([1.0, 2.0, 0.5], dtype=torch.float64)
    cut = probe._last_iters_differentiated(wmmse_beams, 1)
    grads = []
    for fn in (wmmse_beams, cut):
        hh = h.clone().requires_grad_(True)
        w, p = fn(hh, v0, alpha, budget, weight, 1e-11, 5)
        grads.append((w, p, torch.autograd.grad((p * w.abs().sum(-1)).sum(), hh)[0]))
    torch.testing.assert_close(grads[0][0], grads[1][0], rtol=0, atol=0)
    torch.testing.assert_close(grads[0][1], grads[1][1], rtol=0, atol=0)
    assert not torch.allclose(grads[0][2], grads[1][2])
    before = readings.wmmse_beams
    with probe._variant(grad_iters=2):
        assert readings.wmmse_beams is not before
    assert readings.wmmse_beams is before


def test_gpu_sh_parses_and_calls_only_flags_its_scripts_take():
    """benchmarks/gpu.sh (run only where a GPU is lent): bash reads it, and every option it
    passes to a benchmark script is one that script's --help lists."""
    import re

    sh = BENCHMARKS / "gpu.sh"
    assert subprocess.run(["bash", "-n", str(sh)], check=False).returncode == 0
    text = sh.read_text(encoding="utf-8").replace("\\\n", " ")
    calls = re.findall(r"python (benchmarks/\w+\.py)([^\n]*)", text)
    assert {c[0] for c in calls} >= {
        "benchmarks/device_check.py",
        "benchmarks/bench_env.py",
        "benchmarks/bench_sac.py",
        "benchmarks/bench_optimise.py",
    }
    helptext = {
        script: subprocess.run(
            [sys.executable, str(BENCHMARKS.parent / script), "--help"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout
        for script in {c[0] for c in calls}
    }
    for script, args in calls:
        for flag in re.findall(r"(--[a-z][a-z0-9-]*)", args):
            assert flag in helptext[script], f"gpu.sh passes {flag} to {script}"


def test_the_flight_value_probe_features_targets_and_value():
    """probes/flight_value.py: one feature row per (UAV, entity) pair, differentiable in the
    UAVs' positions; the discounted return that follows each slot; a value that is a sum over
    the pairs (the same for the entities in another order)."""
    import importlib.util

    import torch

    from maisac.config import ScenarioConfig
    from maisac.env import MAISACVectorEnv

    spec = importlib.util.spec_from_file_location(
        "flight_value_probe", BENCHMARKS / "probes" / "flight_value.py"
    )
    probe = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(probe)
    cfg = ScenarioConfig()
    env = MAISACVectorEnv(2, cfg)
    env.reset(seed=3)
    st = env.core.state
    pos = st.uav_pos.clone().requires_grad_(True)
    x = probe.next_features(cfg, pos, st.geometry(), st.ground_vel, 5)
    E = cfg.k_targets + cfg.k_users
    assert x.shape == (2, cfg.n_uav, E, 13) and torch.isfinite(x).all()
    (grad,) = torch.autograd.grad(x.sum(), pos)
    assert torch.isfinite(grad).all() and bool((grad != 0).any())
    R = torch.tensor([[1.0], [2.0], [4.0]])
    torch.testing.assert_close(probe.targets(R, 0.5), torch.tensor([[2.0 + 0.5 * 4], [4.0], [0.0]]))
    w = probe.Value(x.detach(), torch.tensor([0.0, 1.0]))
    perm = torch.randperm(E, generator=torch.Generator().manual_seed(0))
    torch.testing.assert_close(w(x.detach()[:, :, perm]), w(x.detach()), rtol=1e-5, atol=1e-4)
    assert w(x.detach()).shape == (2,)
