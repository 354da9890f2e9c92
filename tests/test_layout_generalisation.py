"""benchmarks/probes/layout_generalisation.py: the scores' invariants on real slot models, and the
script end to end on a smoke run (its two lines, its clear refusals)."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from maisac.cli import main
from maisac.config import ScenarioConfig
from maisac.env import MAISACVectorEnv

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "probes" / "layout_generalisation.py"


def _module():
    spec = importlib.util.spec_from_file_location("layout_generalisation", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(SCRIPT), *args], capture_output=True, text=True, check=False
    )


@pytest.fixture(scope="module")
def slots():
    """Slot models and actions of 3 slots of the default scenario (random actions)."""
    venv = MAISACVectorEnv(3, ScenarioConfig())
    venv.reset(seed=5)
    rng = np.random.default_rng(0)
    act = rng.uniform(-1, 1, (3, venv.single_action_space.shape[0]))
    _, _, _, _, info = venv.step(act)
    return venv, torch.as_tensor(info["slot_model"]), torch.as_tensor(act)


def test_zero_policy_scores_as_the_equal_split_and_the_optimum_is_never_below(slots):
    env, models, act = slots
    known = env.power_entries()
    mod = _module()
    zero = mod.scores(env, models, act, torch.zeros(3, int(known.sum())), iters=0)
    assert zero["policy"] == pytest.approx(zero["equal"], abs=1e-12)
    assert zero["optimum"] == pytest.approx(zero["equal"], abs=1e-12)
    # the equal split's value by hand: the slot model at zero logits, the rest of the action kept
    a = act.clone().double()
    a[:, known] = 0.0
    assert zero["equal"] == pytest.approx(env.slot_model_reward(models.double(), a).mean().item())
    res = mod.scores(env, models, act, act[:, known], iters=40)
    assert res["optimum"] >= max(res["policy"], res["equal"])
    assert res["optimum"] > res["equal"] + 1e-3  # Adam from the equal split does improve it


def test_script_on_a_smoke_run_and_its_refusals(tmp_path):
    run = tmp_path / "run"
    assert main(["train", "--profile", "smoke", "--seed", "1", "--out", str(run), "--quiet"]) == 0
    done = _run(str(run), "--episodes", "2", "--iters", "2")
    assert done.returncode == 0, done.stderr
    assert "buffer (" in done.stdout and "fresh (2 episodes from seed 10000)" in done.stdout
    bad = _run(str(run), "--episodes", "0")
    assert bad.returncode != 0 and "--episodes: must be >= 1" in bad.stderr
    ppo = tmp_path / "ppo"
    args = ["train", "--profile", "smoke", "--algo", "ppo", "--out", str(ppo), "--quiet"]
    assert main(args) == 0
    refused = _run(str(ppo))
    assert refused.returncode != 0 and "whose buffer keeps the slot models" in refused.stderr
