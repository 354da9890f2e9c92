"""Per-slot upper reference: a global search over antenna positions, then gradient ascent on
beams and power at each layout found (beyond the paper; docs/model.md §10).

For the UAV positions and association of a slot, `optimise_slot` maximises the part of reward
(20) that the non-flight actions control, ``se - sensing penalty`` (`SlotPhysics.objective`),
over the beams, power logits and antenna positions the reading leaves to the action. It splits
the problem where it is hard:

1. **Antenna positions** (MA schemes with ``antenna_action`` 'positions' or 'aperture'). The
   objective oscillates in each position with period lambda / |cos theta_i - cos theta_j|, so a
   local ascent from one layout stalls in the first ripple. `search_layouts` does a per-antenna
   line search instead: for one antenna at a time (the others held), every point of a fine grid
   over [-D_off, D_off] that keeps (17c)-(17d) is scored at once, with the beams that follow in
   closed form from the layout (weighted-MMSE user beams, clutter-aware target beams:
   `beam_action='wmmse'`) and an equal power split; the best point is kept, sweeping over every
   antenna of every UAV (coordinate ascent, alternating between UAVs because of interference).
   It starts from the fixed half-wavelength layout and from random feasible layouts.
2. **Beams and power** at each layout so found, and always at the fixed layout itself: Adam
   through the differentiable physics, in the action space itself (tanh-parametrised, so every
   iterate is an action the environment accepts), from the closed-form beams (at the equal
   split, and at the logits nearest the closed form's own split), from the heuristic's beams
   and from random beams, all layouts and starts batched in one tensor. The best iterate is
   kept. A reading with no beams in the action (the default 'wmmse') leaves Adam the power
   logits, through its own beams.

The fixed layout with the heuristic's own action is always among the candidates, so the result
is never below the heuristic's; and an MA scheme's candidates contain the fixed-array scheme's,
computed the same way, so on the same slot MA is never below FA (tested).

`upper_reference` replays an episode of any policy with its velocity actions unchanged (so the
UAV trajectories, association and users are the same, all randomness being pre-drawn at reset)
and the rest of each action replaced by the optimiser's: what a policy could reach at those
positions. `ma_gain_at_optimum` measures MA against FA at the optimum on the same slots
(``maisac reproduce fig3-optimum``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
import torch
from torch import Tensor

from maisac.antenna import aperture_positions, ma_positions
from maisac.env import MAISACEnv, ScenarioCore
from maisac.readings import ApertureAntennas, slot_beams
from maisac.scenario import SlotOutcome, SlotPhysics
from maisac.sensing import sensing_ok_fraction

__all__ = [
    "OptimiserSettings",
    "optimise_slot",
    "optimise_slots",
    "search_layouts",
    "upper_reference",
    "full_search",
    "paper_search",
]


@dataclass(frozen=True)
class OptimiserSettings:
    """Settings of the per-slot optimiser."""

    restarts: int = 1
    """Random beam (and power) starts per layout, besides the closed-form and heuristic ones."""
    iters: int = 300
    """Adam steps per start."""
    lr: float = 0.02
    """Adam learning rate on the unconstrained parameters."""
    seed: int = 0
    """Seed of the random starts (beams, power and layouts)."""
    grid: int = 64
    """Points of the per-antenna line search across [-D_off, D_off] (0: no layout search)."""
    sweeps: int = 2
    """Passes of the line search over every antenna of every UAV."""
    layout_starts: int = 8
    """Random feasible layouts the line search also starts from, besides the fixed one."""

    def __post_init__(self):
        for name in ("restarts", "iters", "grid", "sweeps", "layout_starts"):
            if int(getattr(self, name)) < 0:
                raise ValueError(f"{name}: must be >= 0, got {getattr(self, name)}")
        if not self.lr > 0:
            raise ValueError(f"lr: must be > 0, got {self.lr}")


def _ok_fraction(info: dict) -> float:
    """A slot's fraction of targets meeting Gamma_thr (`maisac.sensing.sensing_ok_fraction`)."""
    ok = info["sensing_ok"]
    return sensing_ok_fraction(ok.sum(), ok.size)


def _atanh(x: Tensor) -> Tensor:
    return torch.atanh(x.clamp(-0.999, 0.999))


def _objective(physics: SlotPhysics, out: SlotOutcome) -> Tensor:
    """se - sensing penalty of an outcome (`SlotPhysics.objective`)."""
    se, pen = physics.objective(out.user_sinr, out.sensing_sinr)
    return se - pen


def _closed_form_physics(core: ScenarioCore) -> SlotPhysics:
    """The physics whose beams are computed in closed form from the slot: the core's own where
    its beam reading computes them ('wmmse', 'slnr'), else the default 'wmmse' reading."""
    if core.layout.beams.per_slot == 0:
        return core.physics
    return SlotPhysics(core.cfg.replace(beam_action="wmmse"), core.dtype, core.device)


def _closed_form(core: ScenarioCore, b: int, r: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Score C layouts r [C, N, M] of copy b's slot with the closed-form beams of the slot
    (`_closed_form_physics`: weighted-MMSE user beams) at an equal split of the logits. Returns
    the objective [C], those beams in service-slot form [C, N, xi, M] and the watts [C, N, E]
    they carry."""
    physics = _closed_form_physics(core)
    state = core.state.expand(b, r.shape[0])
    zero = physics.layout.power.zero(r.shape[0], core.dtype, core.device)  # equal power
    out = physics.evaluate(state, r, None, zero)
    return _objective(physics, out), physics.slot_beams(state, out.beams), out.power


def search_layouts(core: ScenarioCore, b: int, settings: OptimiserSettings) -> Tensor:
    """Antenna layouts for copy b's slot from the per-antenna line search (module docstring).

    Returns [1 + layout_starts, N, M] metres: the search's result from the fixed layout and
    from each random start (`ApertureAntennas`: [1, N, M], the best spacing of each UAV on a
    grid, UAV by UAV). Every layout meets (17c) and (17d). With ``grid=0``: no layout.
    """
    cfg = core.cfg
    if settings.grid == 0:
        return core.fa_r.expand(1, cfg.n_uav, cfg.n_antennas)[:0].clone()
    if isinstance(core.layout.antennas, ApertureAntennas):
        return _search_apertures(core, b, settings)
    return _search_positions(core, b, settings)


def _search_apertures(core: ScenarioCore, b: int, settings: OptimiserSettings) -> Tensor:
    """One spacing per UAV: score the grid for each UAV in turn, the others held (from -1):
    [1, N, M]."""
    cfg = core.cfg
    N, M, dt, dev = cfg.n_uav, cfg.n_antennas, core.dtype, core.device
    a = torch.linspace(-1.0, 1.0, max(settings.grid, 2), dtype=dt, device=dev)
    cur = torch.full((N,), -1.0, dtype=dt, device=dev)
    for _ in range(max(settings.sweeps, 1)):
        for n in range(N):
            cand = cur.expand(len(a), N).clone()
            cand[:, n] = a
            obj = _closed_form(core, b, aperture_positions(cand, M, cfg.d_off_m, cfg.d_min_m))[0]
            cur = cand[int(obj.argmax())].clone()
    return aperture_positions(cur, M, cfg.d_off_m, cfg.d_min_m)[None]


def _search_positions(core: ScenarioCore, b: int, settings: OptimiserSettings) -> Tensor:
    """The per-antenna line search from the fixed layout and ``layout_starts`` random ones:
    [1 + layout_starts, N, M], sorted."""
    cfg = core.cfg
    N, M, dt, dev = cfg.n_uav, cfg.n_antennas, core.dtype, core.device
    fa = core.fa_r.expand(1, N, M)
    gen = torch.Generator().manual_seed(settings.seed + 1)  # drawn on the CPU: every device
    u = torch.rand(settings.layout_starts, N, M, generator=gen, dtype=dt, device="cpu")
    rand = u.to(dev) * 2 - 1
    starts = torch.cat([fa, ma_positions(rand, cfg.d_off_m, cfg.d_min_m)], dim=0)  # [S, N, M]
    S, G = starts.shape[0], settings.grid
    grid = torch.linspace(-cfg.d_off_m, cfg.d_off_m, G, dtype=dt, device=dev)
    cur = starts.clone()
    cur_obj = _closed_form(core, b, cur)[0]
    for _ in range(settings.sweeps):
        for n in range(N):
            for m in range(M):
                others = torch.cat([cur[:, n, :m], cur[:, n, m + 1 :]], dim=-1)  # [S, M-1]
                gap = (grid[None, :, None] - others[:, None, :]).abs()  # [S, G, M-1]
                ok = (gap >= cfg.d_min_m - 1e-12).all(-1)  # [S, G]
                vals = torch.where(ok, grid.expand(S, G), cur[:, n, m : m + 1])  # infeasible: stay
                cand = cur[:, None].expand(S, G, N, M).clone()
                cand[:, :, n, m] = vals
                obj = _closed_form(core, b, cand.reshape(S * G, N, M))[0]
                obj = obj.reshape(S, G)
                i = obj.argmax(-1)
                take = obj.gather(-1, i[:, None])[:, 0] > cur_obj
                new = cand[torch.arange(S, device=dev), i]
                cur = torch.where(take[:, None, None], new, cur)
                cur_obj = torch.where(take, obj.gather(-1, i[:, None])[:, 0], cur_obj)
    return torch.sort(cur, dim=-1).values


def _starts(
    core: ScenarioCore, b: int, layouts: Tensor, settings: OptimiserSettings, lg_shape
) -> tuple[list[Tensor], list[Tensor]]:
    """The starts of `_solve_at_layouts`: beams [L, N, xi, M] each (the closed-form beams,
    the heuristic's maximum-ratio beams and ``restarts`` random ones; none when the reading has
    no beams in the action) and logits [1, ...] each (zero, zero, and random ones)."""
    L, dt, dev = layouts.shape[0], core.dtype, core.device
    has_beams = core.layout.beams.per_slot > 0
    gen = torch.Generator().manual_seed(settings.seed)  # drawn on the CPU: every device
    starts_lg = [torch.zeros(1, *lg_shape, dtype=dt, device=dev)]
    starts_b: list[Tensor] = []
    if has_beams:
        _, closed, watts = _closed_form(core, b, layouts)  # [L, N, xi, M], [L, N, E]
        starts_b += [closed, closed, core.physics.mr_slot_beams(core.state.expand(b, L), layouts)]
        # the closed form's beams at the equal split, and at the logits nearest its own split
        state = core.state.expand(b, L)
        near = core.layout.power.encode(watts, state.alpha)  # [L, ...]
        starts_lg += [_atanh(near), starts_lg[0]]
    for _ in range(settings.restarts):
        if has_beams:
            shape = closed.shape
            starts_b.append(
                torch.complex(
                    torch.randn(shape, generator=gen, dtype=dt, device="cpu"),
                    torch.randn(shape, generator=gen, dtype=dt, device="cpu"),
                ).to(dev)
            )
        starts_lg.append(
            0.5 * torch.randn(1, *lg_shape, generator=gen, dtype=dt, device="cpu").to(dev)
        )
    return starts_b, starts_lg


def _to_action(br: Tensor, bi: Tensor, lg_u: Tensor, has_beams: bool):
    """The unconstrained parameters -> the action's beams (scaled into [-1, 1]: only their
    direction matters) and logits (tanh)."""
    if not has_beams:
        return None, torch.tanh(lg_u)
    beams = torch.complex(br, bi)
    scale = torch.maximum(br.abs().amax(-1, keepdim=True), bi.abs().amax(-1, keepdim=True))
    return beams / scale.clamp_min(1e-12), torch.tanh(lg_u)


def _solve_at_layouts(
    core: ScenarioCore, b: int, layouts: Tensor, settings: OptimiserSettings
) -> tuple[Tensor, Tensor | None, Tensor, Tensor]:
    """Beams and power logits for copy b's slot at each of L fixed layouts [L, N, M], by Adam
    from the closed-form beams, the heuristic's beams and ``restarts`` random starts, all at
    once. Returns the best of each layout: objective [L], beams [L, N, xi, M] (None when the
    reading has none in the action), logits [L, ...] in [-1, 1], and the layouts."""
    L, dt, dev = layouts.shape[0], core.dtype, core.device
    lg_shape = core.layout.power.shape
    has_beams = core.layout.beams.per_slot > 0
    starts_b, starts_lg = _starts(core, b, layouts, settings, lg_shape)
    S = len(starts_lg)
    C = S * L
    state, physics = core.state.expand(b, C), core.physics
    r = layouts.repeat(S, 1, 1)  # candidate c = start c // L at layout c % L
    lg_u = torch.cat([x.expand(L, *lg_shape) for x in starts_lg], dim=0).clone()
    if has_beams:
        br0 = torch.cat(starts_b, dim=0)
        br, bi = br0.real.clone(), br0.imag.clone()
    else:
        br, bi = (torch.zeros(C, 0, dtype=dt, device=dev) for _ in range(2))
    params = [br.requires_grad_(True), bi.requires_grad_(True), lg_u.requires_grad_(True)]
    best_obj = torch.full((C,), -math.inf, dtype=dt, device=dev)
    best_b: Tensor | None = None
    best_lg = torch.zeros_like(lg_u)
    opt = torch.optim.Adam(params, lr=settings.lr)
    for it in range(settings.iters + 1):
        beams, logits = _to_action(*params, has_beams)
        obj = _objective(physics, physics.evaluate(state, r, beams, logits))
        better = obj.detach() > best_obj
        if better.any():
            best_obj = torch.where(better, obj.detach(), best_obj)
            lg_m = better.view(C, *([1] * (logits.dim() - 1)))
            best_lg = torch.where(lg_m, logits.detach(), best_lg)
            if has_beams:
                bd = beams.detach()
                m = better.view(C, 1, 1, 1)
                best_b = bd if best_b is None else torch.where(m, bd, best_b)
        if it == settings.iters:
            break
        opt.zero_grad()
        (-obj.sum()).backward()
        opt.step()
    # the best start of each layout
    per = best_obj.reshape(S, L)
    k = per.argmax(0)  # [L]
    pick = k * L + torch.arange(L, device=dev)
    return (
        per.gather(0, k[None])[0],
        None if best_b is None else best_b[pick],
        best_lg[pick],
        layouts,
    )


def optimise_slot(
    core: ScenarioCore,
    velocity: Tensor | None = None,
    settings: OptimiserSettings = OptimiserSettings(),
) -> tuple[Tensor, Tensor]:
    """Best beams, power logits and antenna positions for the core's current slot.

    Inputs
        core : a reset `ScenarioCore` (each of its B copies is optimised on its own)
        velocity : [B, N, 3] velocity part to put in the returned action (default: zeros)
        settings : `OptimiserSettings`
    Returns
        action : [B, size] in [-1, 1], the best action found
        objective : [B], its se - sensing penalty (bit/s/Hz)
    """
    lay = core.layout
    B, N, dt = core.B, core.cfg.n_uav, core.dtype
    if velocity is None:
        velocity = torch.zeros(B, N, 3, dtype=dt, device=core.device)
    heur = lay.split(core.heuristic_action())
    own = core.physics.antenna_positions(core.state, heur.antennas)  # the reading's own layout
    acts, objs = [], []
    for b in range(B):
        # The layout the environment uses without a layout search (FA schemes, fixed arrays), and
        # always a candidate: solved on its own, as the FA scheme solves it, so that the batch
        # shapes and with them every rounding are the same (Adam's path on this non-convex
        # objective depends on the last bit), and MA >= FA holds exactly on the same slot.
        res = [_solve_at_layouts(core, b, own[b : b + 1].clone(), settings)]
        searches = lay.antennas.searches_layout
        searched = search_layouts(core, b, settings) if searches else None
        if searched is not None and len(searched):
            res.append(_solve_at_layouts(core, b, searched, settings))
        obj = torch.cat([x[0] for x in res])
        beams = None if res[0][1] is None else torch.cat([x[1] for x in res])
        logits = torch.cat([x[2] for x in res])
        layouts = torch.cat([x[3] for x in res])
        i = int(obj.argmax())
        # the entries of the chosen layout (ignored by the environment without a search)
        ant = lay.antennas.encode(layouts[i]) if searches else heur.antennas[b]
        acts.append(
            lay.join(
                velocity[b].to(core.device, dt),
                ant.clamp(-1, 1),
                None if beams is None else beams[i],
                logits[i],
            )
        )
        objs.append(obj[i])
    return torch.stack(acts).clamp(-1, 1), torch.stack(objs)


def _play(config, policy, seed: int, slots: int | None, device="cpu"):
    """One episode of `policy` (`upper_reference`): the actions (clipped), the UAV positions
    before each and after the last, the slot models, and the per-slot reward, sum rate and
    sensing."""
    env = MAISACEnv(config, device=device)
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    T = slots or env.config.episode_slots
    actions, models, positions = [], [], []
    pol = {"reward": [], "sum_rate_mbps": [], "sensing_ok": []}
    for _ in range(T):
        positions.append(env.core.state.uav_pos.clone())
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
        models.append(info["slot_model"])
        pol["reward"].append(r)
        pol["sum_rate_mbps"].append(info["sum_rate_mbps"])
        pol["sensing_ok"].append(_ok_fraction(info))
        if trunc:
            break
    positions.append(env.core.state.uav_pos.clone())  # where the last slot flew the UAVs
    return env, actions, np.stack(models), positions, pol


def upper_reference(
    config,
    policy: str | Callable[[np.ndarray], np.ndarray],
    seed: int,
    settings: OptimiserSettings = OptimiserSettings(),
    slots: int | None = None,
    search=None,
    trace: list | None = None,
    device: torch.device | str = "cpu",
) -> dict[str, np.ndarray]:
    """Run `policy` for one episode, then replay its flight with optimised beams/power/antennas.

    Every slot of the episode is optimised at once by `optimise_slots`, from the slot models
    the policy's own steps reported (so at the policy's UAV positions, association and draws),
    starting also from the policy's actions and the search reading's heuristic; the optimised
    actions are then replayed with the UAVs flown to the policy's positions (``uav_next``: the
    `"ascent"` flight depends on the slot's layout, so the velocity entries alone would not fly
    the same path; every other draw is made at reset; checked slot by slot).

    Inputs
        config : `ScenarioConfig`
        policy : "heuristic", "random", or a callable obs -> action
        seed : episode seed (both runs use it)
        settings : `OptimiserSettings` (restarts, iters, lr, seed)
        slots : stop after this many slots (default: the whole episode)
        search : the `ScenarioConfig` whose action the optimiser searches at the policy's flight
            (default: ``config``). It may differ from ``config`` only in ``beam_action``,
            ``power_action``, ``antenna_action``, ``wmmse_iters``, ``antenna_candidates``,
            ``antenna_sweeps`` and ``flight_action`` (the flight is the policy's, replayed): for
            example ``config.replace(antenna_action="positions", wmmse_iters=20)``
            (`full_search`), or the paper's action `paper_search`.
        trace : a list that receives `optimise_slots`' (iteration, seconds, mean objective)
        device : the torch device of the environments and the optimiser
    Returns
        dict of per-slot arrays: ``policy_reward``, ``policy_sum_rate_mbps``,
        ``policy_sensing_ok``, ``optimised_reward``, ``optimised_sum_rate_mbps``,
        ``optimised_sensing_ok``, ``heuristic_objective`` and ``optimised_objective``
        (se - sensing penalty of the search reading's heuristic and of the optimised action at
        the same slot), and ``seconds`` (the optimiser's wall time, one value).
    """
    search = config if search is None else search
    free = {
        "beam_action",
        "power_action",
        "antenna_action",
        "wmmse_iters",
        "antenna_candidates",
        "antenna_sweeps",
        "flight_action",
    }
    differ = sorted(k for k, v in config.to_dict().items() if search.to_dict()[k] != v)
    if set(differ) - free:
        raise ValueError(
            f"search: may differ from config only in {sorted(free)}, differs in "
            f"{sorted(set(differ) - free)}"
        )
    env, actions, models, positions, pol = _play(config, policy, seed, slots, device)
    own_layout = env.core.layout
    env = MAISACEnv(search, device=device)
    env.reset(seed=seed)
    core, lay = env.core, env.core.layout
    T = len(actions)
    acts = torch.as_tensor(np.stack(actions), dtype=core.dtype, device=core.device)
    vel = own_layout.split(acts).velocity
    # the search reading's heuristic at each slot, and the policy's own entries where the
    # readings agree
    heur = []
    for t in range(T):
        if t:
            a = lay.join(vel[t - 1 : t], *lay.split(heur[-1])[1:])[0].cpu().numpy()
            env.step(a, uav_next=positions[t][0])
        if not torch.allclose(core.state.uav_pos, positions[t]):
            raise RuntimeError(f"upper_reference: the replay left the policy's flight at slot {t}")
        heur.append(core.heuristic_action())
    heur = torch.cat(heur)
    same = own_layout == lay
    base = acts if same else lay.join(vel, *lay.split(heur)[1:])
    heur = lay.join(vel, *lay.split(heur)[1:])
    m = torch.as_tensor(models, device=core.device)
    t0 = time.perf_counter()
    best, obj = optimise_slots(search, m, base, settings, trace=trace, extra=[heur])
    seconds = time.perf_counter() - t0
    heur_obj = core.physics.slot_model_reward(m.to(core.dtype), heur)
    env = MAISACEnv(search, device=device)
    env.reset(seed=seed)
    out = {"reward": [], "sum_rate_mbps": [], "sensing_ok": []}
    for t in range(T):
        if not torch.allclose(env.core.state.uav_pos, positions[t]):
            raise RuntimeError(f"upper_reference: the replay left the policy's flight at slot {t}")
        _, r, _, _, info = env.step(best[t].cpu().numpy(), uav_next=positions[t + 1][0])
        out["reward"].append(r)
        out["sum_rate_mbps"].append(info["sum_rate_mbps"])
        out["sensing_ok"].append(_ok_fraction(info))
    return {
        "policy_reward": np.array(pol["reward"]),
        "policy_sum_rate_mbps": np.array(pol["sum_rate_mbps"]),
        "policy_sensing_ok": np.array(pol["sensing_ok"]),
        "optimised_reward": np.array(out["reward"]),
        "optimised_sum_rate_mbps": np.array(out["sum_rate_mbps"]),
        "optimised_sensing_ok": np.array(out["sensing_ok"]),
        "heuristic_objective": heur_obj.cpu().numpy(),
        "optimised_objective": obj.cpu().numpy(),
        "seconds": np.array(seconds),
    }


def full_search(config, wmmse_iters: int = 20):
    """The search of ``examples/upper_reference.py --search full`` for ``config``: the weighted-
    MMSE beams iterated ``wmmse_iters`` times, the power logits (the targets' power and the
    users' weights) and every antenna's position (``antenna_action='positions'``, on MA
    schemes) all free. (The paper's action, free beams with the power split of bounded logits,
    reaches less: the logits cannot give a user less than e^-2 of another's power.)"""
    return config.replace(beam_action="wmmse", antenna_action="positions", wmmse_iters=wmmse_iters)


def paper_search(config):
    """The search of ``examples/upper_reference.py --search paper`` for ``config``: the paper's
    action, free beams (``beam_action='absolute'``) and antenna positions, with the power split
    of bounded logits (`ScenarioConfig.with_beams`: the ascent flight becomes the residual
    one); `upper_reference` replays the policy's own flight, whatever the search reading's."""
    return config.with_beams("absolute").replace(antenna_action="positions")


# ---------------------------------------------------------------------------------------------
# MA against FA at the optimum (the paper's fig. 3 question, without a learner)
# ---------------------------------------------------------------------------------------------
ARRANGEMENTS = ("ma", "fa", "fa_matched", "heuristic")
"""What `ma_gain_episode` scores at each measured slot: the optimiser with movable antennas
(scheme1), the optimiser with the fixed half-wavelength array (scheme2) at the same settings,
the same with as many Adam starts as the MA search used (random restarts in place of layouts,
so that MA's gain is not a matter of more starts), and the FA heuristic (maximum-ratio beams,
equal power)."""


def matched_restarts(settings: OptimiserSettings) -> int:
    """Random restarts that give the fixed array as many Adam starts as the MA search uses:
    (3 + restarts) starts at each of the 2 + layout_starts layouts (the fixed one and the line
    search's results), against 3 + restarts at the fixed layout alone (with beams in the
    action: the closed-form beams at the equal split and at their own split, maximum ratio)."""
    per = 3 + settings.restarts
    return per * (2 + settings.layout_starts) - 3


def ma_gain_episode(
    config,
    seed: int,
    slots: list[int],
    settings: OptimiserSettings = OptimiserSettings(),
) -> list[dict]:
    """MA against FA at the optimum on the same slots of one episode.

    Four copies of the episode (seed ``seed``) fly the heuristic's path: scheme1 (MA) and three
    of scheme2 (FA), all with free beams (``beam_action='absolute'``) and antenna positions in the
    action (``antenna_action='positions'``). Their UAV positions and association are the same
    at every slot (the flight does not depend on beams, power or antennas; checked). At each slot
    of ``slots`` each copy plays one of `ARRANGEMENTS` (the optimiser's action, or the
    heuristic's) and the slot's reward (20), sum rate and sensing are read from its step.

    Inputs
        config : `ScenarioConfig` of the scenario; its scheme and action readings are replaced
            as above, and ``flight_action='residual'`` keeps the heuristic's flight
        seed : episode seed
        slots : slot indices to measure (< episode_slots)
        settings : `OptimiserSettings` (FA-matched: `matched_restarts` random restarts)
    Returns
        one dict per measured slot and arrangement: ``n_antennas``, ``episode``, ``slot``,
        ``arrangement``, ``objective`` (se - sensing penalty, bit/s/Hz), ``reward``,
        ``sum_rate_mbps``, ``sensing_ok`` (fraction of targets meeting Gamma_thr), ``seconds``
        (optimiser wall time for that slot)
    """
    T = config.episode_slots
    bad = [t for t in slots if not 0 <= t < T]
    if bad:
        raise ValueError(f"slots: must lie in [0, episode_slots={T}), got {bad}")
    readings = dict(beam_action="absolute", antenna_action="positions", flight_action="residual")
    envs = {
        "ma": MAISACEnv(config.replace(scheme="scheme1", **readings)),
        **{a: MAISACEnv(config.replace(scheme="scheme2", **readings)) for a in ARRANGEMENTS[1:]},
    }
    chosen = {
        "ma": settings,
        "fa": settings,
        "fa_matched": replace(settings, restarts=matched_restarts(settings)),
    }
    for env in envs.values():
        env.reset(seed=seed)
    want, rows = set(slots), []
    for t in range(max(slots) + 1):
        ref = envs["ma"].core.state
        for name, env in envs.items():
            state = env.core.state
            if not (
                torch.equal(state.uav_pos, ref.uav_pos)
                and torch.equal(state.assoc.alpha_users, ref.assoc.alpha_users)
                and torch.equal(state.assoc.alpha_targets, ref.assoc.alpha_targets)
            ):
                raise RuntimeError(f"ma_gain_episode: {name} left the common flight at slot {t}")
        for name, env in envs.items():
            act, sec = env.heuristic_action(), 0.0
            if t in want and name != "heuristic":
                t0 = time.perf_counter()
                act = optimise_slot(env.core, settings=chosen[name])[0][0].cpu().numpy()
                sec = time.perf_counter() - t0
            _, r, _, _, info = env.step(act)
            if t in want:
                se, pen = float(info["spectral_efficiency"]), float(info["sensing_penalty"])
                rows.append(
                    {
                        "n_antennas": config.n_antennas,
                        "episode": seed,
                        "slot": t,
                        "arrangement": name,
                        "objective": se - pen,
                        "reward": float(r),
                        "sum_rate_mbps": float(info["sum_rate_mbps"]),
                        "sensing_ok": _ok_fraction(info),
                        "seconds": sec,
                    }
                )
    return rows


# ---------------------------------------------------------------------------------------------
# The batched optimiser: many slots in one call, through their slot models
# ---------------------------------------------------------------------------------------------
def _closed_form_start(physics: SlotPhysics, geom, r: Tensor) -> tuple[Tensor | None, Tensor]:
    """The closed-form start of a batch of slots (`SlotGeometry` ``geom``) at layouts r
    [T, N, M]: the weighted-MMSE beams in service-slot form (None when the reading has no beams
    in the action) and the logits nearest their split (zero under a reading that computes its
    own beams: its equal split is its heuristic)."""
    lay = physics.layout
    T = r.shape[0]
    dt, dev = physics.dtype, r.device
    if lay.beams.per_slot == 0:
        return None, lay.power.zero(T, dt, dev)
    closed = SlotPhysics(physics.cfg.replace(beam_action="wmmse"), dt, dev)
    out = closed.evaluate_geometry(geom, r, None, closed.layout.power.zero(T, dt, dev))
    beams = slot_beams(out.beams, geom.alpha, physics.cfg.xi)
    return beams, lay.power.encode(out.power, geom.alpha)


def optimise_slots(
    config,
    models: Tensor,
    actions: Tensor,
    settings: OptimiserSettings = OptimiserSettings(),
    trace: list | None = None,
    extra: list[Tensor] = (),
) -> tuple[Tensor, Tensor]:
    """Best beams, power logits and antenna entries for T slots at once, from their slot
    models (beyond the paper; docs/model.md §10): the batched per-slot optimiser.

    Each slot's reward as a function of its action is `SlotPhysics.slot_model_reward` of its
    stored `SlotGeometry` (exactly the step's, less the collision penalty), so every slot of an
    episode is optimised in one tensor: Adam (``iters`` steps, ``lr``) on the entries the slot
    decides (all but the velocity, which stays ``actions``'), tanh-parametrised so that every
    iterate is an action, from these starts at once:

    - the closed form at the slot's own layout (the weighted-MMSE beams and the logits nearest
      their split, `_closed_form_start`; a reading without beams in the action: its equal split),
      and ``actions`` themselves (the policy's), their antenna entries held (so that the result
      is never below what the slot's own layout allows from these starts);
    - where the antennas are in the action (``antenna_action`` 'positions' or 'aperture' on an MA
      scheme): the same two at the fixed lambda/2 array, held too (so that MA is never below FA
      from these starts), and free from the slot's own layout;
    - ``extra`` ([T, A] actions, e.g. the reading's heuristic), as given, held too;
    - ``restarts`` random starts, free.

    The best iterate of each slot is kept (with ``trace``, a list, it receives (iteration,
    seconds, mean best objective) after each step: the objective against time). Every tensor
    is made on ``models``' device; the random starts are drawn on the CPU, so they are the same
    on every device.

    Inputs
        config : the `ScenarioConfig` whose action is searched; ``models`` must come from the
            same scenario (`SlotPhysics.slot_model_size` reals each)
        models : [T, S] slot models (``info['slot_model']``)
        actions : [T, A] actions of ``config`` (the velocity entries are kept)
        settings : `OptimiserSettings` (restarts, iters, lr, seed)
    Returns
        actions : [T, A] in [-1, 1]
        objective : [T] se - sensing penalty of each (bit/s/Hz)
    """
    from maisac.scenario import SlotGeometry

    t0 = time.perf_counter()
    dev = models.device
    physics = SlotPhysics(config, device=dev)
    lay, dt = physics.layout, physics.dtype
    S = physics.slot_model_size
    if models.ndim != 2 or models.shape[1] != S:
        raise ValueError(f"models: must be [T, {S}], got {tuple(models.shape)}")
    if actions.shape != (models.shape[0], lay.size):
        raise ValueError(
            f"actions: must be [{models.shape[0]}, {lay.size}], got {tuple(actions.shape)}"
        )
    models, actions = models.to(dt), actions.to(dev, dt).clamp(-1, 1)
    T = models.shape[0]
    geom = SlotGeometry.unflat(models, config)
    parts = lay.split(actions)
    searches = lay.antennas.searches_layout
    r_own = geom.r  # the layout the slot used
    own_ant = lay.antennas.encode(r_own).clamp(-1, 1).to(dt) if searches else parts.antennas

    def start(ant: Tensor, r: Tensor) -> list[Tensor]:
        beams, logits = _closed_form_start(physics, geom, r)
        closed = lay.join(parts.velocity, ant, beams, logits)
        policy = lay.join(parts.velocity, ant, parts.beams, parts.logits)
        return [closed, policy]

    # (with the antennas in the action, the slot's own layout is that of its stored geometry,
    # whatever entries ``actions`` hold: the layout the step used)

    held = start(own_ant, r_own) + [x.to(dev, dt).clamp(-1, 1) for x in extra]
    free: list[Tensor] = []
    if searches:
        fa = physics.fa_r.expand(T, config.n_uav, -1)
        held += start(lay.antennas.encode(fa).clamp(-1, 1).to(dt), fa)
        free += start(own_ant, r_own)
    gen = torch.Generator().manual_seed(settings.seed)
    for _ in range(settings.restarts):
        x = torch.rand(T, lay.size, generator=gen, dtype=dt, device="cpu").to(dev) * 2 - 1
        free.append(torch.where(lay.slot_entries().to(dev), x, actions))
    X = torch.cat(held + free, dim=0)  # [C T, A]: start c of slot t at row c T + t
    C = len(held) + len(free)
    known = lay.slot_entries().to(dev)
    move = known.expand(C * T, -1).clone()
    if searches:  # the held starts keep their antenna entries
        ant_entries = lay.join(
            torch.zeros_like(parts.velocity[:1]),
            torch.ones_like(own_ant[:1]),
            None if parts.beams is None else torch.zeros_like(parts.beams[:1]),
            torch.zeros_like(parts.logits[:1]),
        )[0].bool()
        move[: len(held) * T] &= ~ant_entries
    reps = models.repeat(C, 1)
    u = _atanh(X).detach().requires_grad_(True)
    opt = torch.optim.Adam([u], lr=settings.lr)
    best_obj = torch.full((C * T,), -math.inf, dtype=dt, device=dev)
    best_x = X.clone()
    for it in range(settings.iters + 1):
        x = torch.where(move, torch.tanh(u), X)
        obj = physics.slot_model_reward(reps, x)
        better = obj.detach() > best_obj
        best_obj = torch.where(better, obj.detach(), best_obj)
        best_x = torch.where(better[:, None], x.detach(), best_x)
        if trace is not None:
            per = best_obj.reshape(C, T).amax(0)
            trace.append((it, time.perf_counter() - t0, float(per.mean())))
        if it == settings.iters:
            break
        opt.zero_grad()
        (-obj.sum()).backward()
        opt.step()
    k = best_obj.reshape(C, T).argmax(0)  # [T]
    pick = k * T + torch.arange(T, device=dev)
    return best_x[pick].clamp(-1, 1), best_obj[pick]
