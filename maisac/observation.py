"""The observation: the state (18) of a slot, scaled to order one (table in `maisac.env`).

`observation_parts` lists the parts in their order with their sizes; `observe` builds them and
checks each size against that table; `equal_power_sinr_db` is the part beyond the paper that
``observation_features='sinr'`` adds (model.md §10).
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import Tensor

from maisac.config import ScenarioConfig
from maisac.scenario import SlotPhysics, SlotState, equal_split_sinr_db

__all__ = ["observation_parts", "observe", "equal_power_sinr_db"]


def observation_parts(cfg: ScenarioConfig) -> tuple[tuple[str, int], ...]:
    """The parts of the state (18) in their order, with their sizes (`observe` builds them and
    checks each size against this table; MAISACEnv's docstring scales them)."""
    N, Kc, Ks, M = cfg.n_uav, cfg.k_users, cfg.k_targets, cfg.n_antennas
    sinr = (
        (("equal-power SINR in dB / 20, targets (above Gamma_thr) then users", Ks + Kc),)
        if cfg.observation_features == "sinr"
        else ()
    )
    return (
        ("user channels h, Re then Im (7)", 2 * N * Kc * M),
        ("target steering vectors a, Re then Im (6)", 2 * N * Ks * M),
        ("UAV positions", 3 * N),
        ("user positions (x, y)", 2 * Kc),
        ("target positions (x, y)", 2 * Ks),
        ("antenna positions r", N * M),
        ("association alpha, targets then users", N * (Ks + Kc)),
        ("guidance F_n", 3 * N),
        ("array axis (x, y)", 2 * N),
        ("slot t / T", 1),
    ) + sinr


def equal_power_sinr_db(
    physics: SlotPhysics, state: SlotState, heuristic: Tensor, r: Tensor | None = None
) -> Tensor:
    """Every entity's SINR in the coming slot under the zero action's power split (equal
    power) and beams, at the antenna positions r [B, N, M] the heuristic's action then takes
    (`ScenarioCore.slot_layout`; default: the held ones), with every user's clutter RCS at its
    mean: [B, K_s + K_c] dB, targets first as Gamma_s / Gamma_thr, then users as gamma_k (eqs.
    11, 16; -inf for an unserved user). ``heuristic``: the heuristic's action [B, size]
    (`ScenarioCore.heuristic_action`), whose beams and zero power logits it plays. The
    observation's extra part under ``observation_features='sinr'``: what the heuristic's split
    would give each entity, a function of what the state (18) already holds (model.md §10)."""
    cfg = physics.cfg
    _, _, beams, logits = physics.layout.split(heuristic)
    like = {"dtype": physics.dtype, "device": state.uav_pos.device}
    mean_rcs = torch.full((state.B, cfg.k_users), cfg.clutter_rcs_mean_m2, **like)
    r = state.r if r is None else r
    out = physics.evaluate(state, r, beams, logits, clutter_rcs=mean_rcs)
    return equal_split_sinr_db(cfg, out)


def observe(physics: SlotPhysics, state: SlotState, sinr_db: Tensor | None = None) -> np.ndarray:
    """The state (18) of ``state``'s slot, scaled to order one: [B, obs_size] float32 (table in
    `maisac.env.MAISACEnv`), with ``sinr_db`` (`equal_power_sinr_db`) / 20 appended where the
    config observes it."""
    cfg = physics.cfg
    A = cfg.area_m
    a_u, a_t = physics.steering(state, state.r)
    h = physics.user_channels(state, state.r, a_u) * (cfg.z_min_m / math.sqrt(cfg.beta0))
    F = state.assoc.guidance
    F = F / (1.0 + torch.linalg.vector_norm(F, dim=-1, keepdim=True))
    like = {"dtype": physics.dtype, "device": state.uav_pos.device}
    scale = torch.tensor([A, A, cfg.z_max_m], **like)
    B = state.B
    parts = [
        torch.view_as_real(h).movedim(-1, -4).reshape(B, -1),  # |h| <= 1
        torch.view_as_real(a_t).movedim(-1, -4).reshape(B, -1),
        (state.uav_pos / scale).reshape(B, -1),
        (state.user_pos[..., :2] / A).reshape(B, -1),
        (state.target_pos[..., :2] / A).reshape(B, -1),
        (state.r / cfg.d_off_m).reshape(B, -1),
        state.alpha.reshape(B, -1).to(physics.dtype),
        F.reshape(B, -1),
        state.axis[..., :2].reshape(B, -1),
        torch.full((B, 1), state.t / cfg.episode_slots, **like),
    ]
    if sinr_db is not None:
        parts.append(sinr_db / 20.0)
    sizes = [x.shape[-1] for x in parts]
    if sizes != [size for _, size in observation_parts(cfg)]:  # one table, checked each call
        raise RuntimeError(f"observation: parts of sizes {sizes} differ from the table")
    # Every part lies in [-1, 1] by construction; the clamp only absorbs rounding.
    return torch.cat(parts, dim=-1).clamp(-1.0, 1.0).to(torch.float32).cpu().numpy()
