"""Per-slot upper reference: gradient ascent on beams, power and antennas (beyond the paper).

For the UAV positions and association of a slot, `optimise_slot` maximises the part of reward
(20) that the non-flight actions control, ``se - sensing penalty`` (`ScenarioCore.slot_objective`),
over the beams, power logits and antenna positions, by Adam through the differentiable physics,
from the heuristic action and several random restarts. The search runs in the action space
itself (tanh-parametrised, so every iterate is an action the environment accepts), and the best
iterate is kept, so the result is never below the heuristic's.

`upper_reference` replays an episode of any policy with its velocity actions unchanged (so the
UAV trajectories, association and users are the same, all randomness being pre-drawn at reset)
and the rest of each action replaced by the optimiser's: what a policy could reach at those
positions.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from maisac.env import MAISACEnv, ScenarioCore

__all__ = ["OptimiserSettings", "optimise_slot", "upper_reference"]


@dataclass(frozen=True)
class OptimiserSettings:
    """Settings of the per-slot optimiser."""

    restarts: int = 4
    """Random restarts besides the one from the heuristic action."""
    iters: int = 150
    """Adam steps per restart."""
    lr: float = 0.05
    """Adam learning rate on the unconstrained parameters."""
    seed: int = 0
    """Seed of the random restarts."""


def _atanh(x: Tensor) -> Tensor:
    return torch.atanh(x.clamp(-0.999, 0.999))


def optimise_slot(
    core: ScenarioCore,
    velocity: Tensor | None = None,
    settings: OptimiserSettings = OptimiserSettings(),
) -> tuple[Tensor, Tensor]:
    """Best beams, power logits and antenna positions for the core's current slot.

    Inputs
        core : a reset `ScenarioCore` (its B copies are optimised together)
        velocity : [B, N, 3] velocity part to put in the returned action (default: zeros)
        settings : `OptimiserSettings`
    Returns
        action : [B, size] in [-1, 1], the best action found
        objective : [B], its se - sensing penalty (bit/s/Hz)
    """
    lay = core.layout
    dtype = core.dtype
    B, N, M, xi = core.B, lay.n_uav, lay.n_antennas, lay.xi
    if velocity is None:
        velocity = torch.zeros(B, N, 3, dtype=dtype)
    gen = torch.Generator().manual_seed(settings.seed)
    _, ant0, beams0, logits0 = lay.split(core.heuristic_action())

    residual = core.cfg.beam_action == "mr_residual"
    has_beams = beams0 is not None  # 'slnr': the beams follow from the positions, none to search

    def to_action(ant_u, br, bi, lg_u):
        if not has_beams:
            beams = None
        elif residual:  # the residual's entries are bounded, so squash each one
            beams = torch.complex(torch.tanh(br), torch.tanh(bi))
        else:  # only the direction matters: scale the entries into [-1, 1]
            beams = torch.complex(br, bi)
            scale = torch.maximum(br.abs().amax(-1, keepdim=True), bi.abs().amax(-1, keepdim=True))
            beams = beams / scale.clamp_min(1e-12)
        return torch.tanh(ant_u), beams, torch.tanh(lg_u)

    def objective(ant, beams, logits):
        se, pen = core.slot_objective(core.evaluate(core.ma_or_fixed(ant), beams, logits))
        return se - pen

    best_obj = torch.full((B,), -math.inf, dtype=dtype)
    best = [None, None, None]
    for restart in range(settings.restarts + 1):
        if restart == 0:
            br, bi = (beams0.real, beams0.imag) if has_beams else (ant0[..., :0], ant0[..., :0])
            if residual:
                br, bi = _atanh(br), _atanh(bi)
            params = [_atanh(ant0), br.clone(), bi.clone(), _atanh(logits0)]
        else:
            n_b = M if has_beams else 0
            params = [
                torch.randn(ant0.shape, generator=gen, dtype=dtype),
                torch.randn(B, N, xi, n_b, generator=gen, dtype=dtype),
                torch.randn(B, N, xi, n_b, generator=gen, dtype=dtype),
                0.5 * torch.randn(logits0.shape, generator=gen, dtype=dtype),
            ]
        params = [p.detach().requires_grad_(True) for p in params]
        opt = torch.optim.Adam(params, lr=settings.lr)
        for it in range(settings.iters + 1):
            ant, beams, logits = to_action(*params)
            obj = objective(ant, beams, logits)
            better = obj.detach() > best_obj
            if better.any():
                best_obj = torch.where(better, obj.detach(), best_obj)
                for i, x in enumerate((ant, beams, logits)):
                    if x is None:
                        continue
                    x = x.detach()
                    m = better.view(B, *([1] * (x.dim() - 1)))
                    best[i] = x if best[i] is None else torch.where(m, x, best[i])
            if it == settings.iters:
                break
            opt.zero_grad()
            (-obj.sum()).backward()
            opt.step()
    action = lay.join(velocity.to(dtype), best[0], best[1], best[2]).clamp(-1, 1)
    return action, best_obj


def upper_reference(
    config,
    policy: str | Callable[[np.ndarray], np.ndarray],
    seed: int,
    settings: OptimiserSettings = OptimiserSettings(),
    slots: int | None = None,
    search=None,
) -> dict[str, np.ndarray]:
    """Run `policy` for one episode, then replay its flight with optimised beams/power/antennas.

    Inputs
        config : `ScenarioConfig`
        policy : "heuristic", "random", or a callable obs -> action
        seed : episode seed (both runs use it)
        settings : `OptimiserSettings`
        slots : stop after this many slots (default: the whole episode)
        search : the `ScenarioConfig` whose action the optimiser searches at the policy's flight
            (default: ``config``, whose reading may leave only the power split to search: with
            ``beam_action="slnr"`` and ``antenna_action="fixed"``). It may differ from
            ``config`` only in ``beam_action``, ``power_action`` and ``antenna_action``, for
            example ``config.replace(beam_action="absolute", antenna_action="positions")``: free
            beams and antenna positions at the same UAV positions. The replayed UAV positions
            are checked against the policy's, slot by slot.
    Returns
        dict of per-slot arrays: ``policy_reward``, ``policy_sum_rate_mbps``,
        ``policy_sensing_ok``, ``optimised_reward``, ``optimised_sum_rate_mbps``,
        ``optimised_sensing_ok``, ``heuristic_objective`` and ``optimised_objective``
        (se - sensing penalty of the heuristic and of the optimised beams at the same slot).
    """
    search = config if search is None else search
    free = {"beam_action", "power_action", "antenna_action"}
    differ = sorted(k for k, v in config.to_dict().items() if search.to_dict()[k] != v)
    if set(differ) - free:
        raise ValueError(
            f"search: may differ from config only in {sorted(free)}, differs in "
            f"{sorted(set(differ) - free)}"
        )
    env = MAISACEnv(config)
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    T = slots or env.config.episode_slots
    actions, pol = [], {"reward": [], "sum_rate_mbps": [], "sensing_ok": []}
    positions = []
    for _ in range(T):
        positions.append(env.core.uav_pos.clone())
        if policy == "heuristic":
            a = env.heuristic_action()
        elif policy == "random":
            a = env.action_space.sample()
        elif callable(policy):
            a = np.asarray(policy(obs), dtype=np.float32)
        else:
            raise ValueError(f"policy: 'heuristic', 'random' or a callable, got {policy!r}")
        actions.append(np.clip(a, -1, 1))
        obs, r, _, trunc, info = env.step(a)
        pol["reward"].append(r)
        pol["sum_rate_mbps"].append(info["sum_rate_mbps"])
        pol["sensing_ok"].append(info["sensing_ok"].mean() if info["sensing_ok"].size else 1.0)
        if trunc:
            break

    own_layout = env.core.layout
    env = MAISACEnv(search)
    env.reset(seed=seed)
    core = env.core
    out = {"reward": [], "sum_rate_mbps": [], "sensing_ok": [], "heur": [], "opt": []}
    for t, a in enumerate(actions):
        if not torch.allclose(core.uav_pos, positions[t]):
            raise RuntimeError(f"upper_reference: the replay left the policy's flight at slot {t}")
        vel, _, _, _ = own_layout.split(torch.as_tensor(a, dtype=core.dtype)[None])
        heur = core.heuristic_action()
        _, ant, beams, logits = core.layout.split(heur)
        se, pen = core.slot_objective(core.evaluate(core.ma_or_fixed(ant), beams, logits))
        act, obj = optimise_slot(core, vel, settings)
        _, r, _, _, info = env.step(act[0].numpy())
        out["reward"].append(r)
        out["sum_rate_mbps"].append(info["sum_rate_mbps"])
        out["sensing_ok"].append(info["sensing_ok"].mean() if info["sensing_ok"].size else 1.0)
        out["heur"].append(float(se - pen))
        out["opt"].append(float(obj[0]))
    return {
        "policy_reward": np.array(pol["reward"]),
        "policy_sum_rate_mbps": np.array(pol["sum_rate_mbps"]),
        "policy_sensing_ok": np.array(pol["sensing_ok"]),
        "optimised_reward": np.array(out["reward"]),
        "optimised_sum_rate_mbps": np.array(out["sum_rate_mbps"]),
        "optimised_sensing_ok": np.array(out["sensing_ok"]),
        "heuristic_objective": np.array(out["heur"]),
        "optimised_objective": np.array(out["opt"]),
    }
