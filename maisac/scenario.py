"""One slot of the scenario: its frozen state, the physics of a slot, and the episode's draws.

- `SlotState`: the tensors of B copies' current slot (positions, array axis, antenna layout,
  association, clutter RCS), frozen; `SlotState.expand` repeats one copy for many candidate
  actions (what the per-slot optimiser scores at once).
- `SlotPhysics`: what a slot gives for an action, from `maisac.antenna`, `maisac.channel`,
  `maisac.sensing` and the action's readings (`maisac.readings`): `SlotPhysics.evaluate` returns
  a `SlotOutcome`; the part of reward (20) that beams, power and antennas control
  (`SlotPhysics.objective`); the slot's reward model (`SlotPhysics.slot_model_reward`).
- `EpisodeDraw`, `circle`, `ground_velocity`, `move_ground`: the initial layout and all the
  randomness of an episode, drawn at reset, and the ground mobility (model.md §1).

Nothing here computes physics of its own: every equation comes from the modules above.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import NamedTuple

import numpy as np
import torch
from torch import Tensor

from maisac.antenna import cos_steering, fa_positions, steering_vector
from maisac.assoc import AssocResult
from maisac.channel import channel, comm_gains, comm_sinr_of_gains, distance, los_channel, rate
from maisac.config import ScenarioConfig
from maisac.flight import circle_positions
from maisac.readings import ActionLayout, slot_beams
from maisac.sensing import (
    bistatic_scene,
    select_receiver,
    sensing_sinr_of_gains,
    target_sensing_gains,
)

__all__ = [
    "SlotState",
    "SlotOutcome",
    "SlotPhysics",
    "EpisodeDraw",
    "circle",
    "ground_velocity",
    "move_ground",
]


@dataclass(frozen=True)
class SlotState:
    """The current slot of B copies of the scenario (frozen: a step makes a new one)."""

    uav_pos: Tensor
    """[B, N, 3] metres"""
    user_pos: Tensor
    """[B, K_c, 3] metres (z = 0)"""
    target_pos: Tensor
    """[B, K_s, 3] metres (z = 0)"""
    ground_vel: Tensor
    """[B, K_s + K_c, 2] m/s, targets then users: the ground entities' velocity in force"""
    axis: Tensor
    """[B, N, 3] the compensated array axis of the slot's attitude (eq. 5)"""
    r: Tensor
    """[B, N, M] metres, the antenna positions the arrays hold"""
    assoc: AssocResult
    """the slot's association (model.md §6)"""
    clutter_rcs: Tensor
    """[B, K_c] m^2, the users' clutter RCS drawn for the slot"""
    t: int
    """the slot index"""

    @property
    def B(self) -> int:
        return self.uav_pos.shape[0]

    @property
    def alpha(self) -> Tensor:
        """The entity association alpha [B, N, E], E = K_s + K_c (targets then users)."""
        return torch.cat([self.assoc.alpha_targets, self.assoc.alpha_users], dim=-1)

    def expand(self, b: int, copies: int) -> SlotState:
        """Copy b's slot, repeated ``copies`` times (expanded views, not copies of the tensors):
        a state on which `SlotPhysics.evaluate` scores ``copies`` actions of that slot at once."""
        if not 0 <= b < self.B:
            raise ValueError(f"b: must be in [0, {self.B}), got {b}")
        if copies < 1:
            raise ValueError(f"copies: must be >= 1, got {copies}")

        def rep(x):
            return x[b : b + 1].expand(copies, *x.shape[1:]) if isinstance(x, Tensor) else x

        assoc = AssocResult(**{f: rep(v) for f, v in vars(self.assoc).items()})
        tensors = {f.name: rep(getattr(self, f.name)) for f in fields(self) if f.name != "assoc"}
        return replace(self, **tensors, assoc=assoc)


class SlotOutcome(NamedTuple):
    """What one slot gives for an action (`SlotPhysics.evaluate`)."""

    user_sinr: Tensor
    """[B, K_c] gamma_k (eq. 11)"""
    user_rate: Tensor
    """[B, K_c] bit/s (eq. 13)"""
    sensing_sinr: Tensor
    """[B, K_s] Gamma_ks (eq. 16)"""
    receiver: Tensor
    """[B, K_s] long, each target's receiving UAV"""
    clutter: Tensor
    """[B, K_s, K_c] bool, the users that clutter each target's echo (`BistaticScene.mask`)"""
    power: Tensor
    """[B, N, E] watts of every (UAV, entity) pair"""
    beams: Tensor
    """[B, N, E, M] every entity's unit beam from every UAV (a target's: its transmitter's)"""
    comm_gains: Tensor
    """[B, N, K_c, K_c] the users' beam gains (`comm_gains`)"""
    sensing_gains: Tensor
    """[B, K_s] the targets' signal gains (`target_sensing_gains`)"""
    clutter_gains: Tensor
    """[B, K_s] the targets' clutter gains (`target_sensing_gains`)"""


class SlotPhysics:
    """The physics of one slot under a config's action readings (`ActionLayout.of`)."""

    def __init__(self, config: ScenarioConfig, dtype: torch.dtype = torch.float64):
        self.cfg = config
        self.dtype = dtype
        self.layout = ActionLayout.of(config)
        self.fa_r = fa_positions(config.n_antennas, config.d_min_m, dtype=dtype)
        """[M] the fixed half-wavelength layout"""

    def steering(self, state: SlotState, r: Tensor) -> tuple[Tensor, Tensor]:
        """Steering vectors (6) of every UAV toward users [B,N,Kc,M] and targets [B,N,Ks,M]."""
        lam = self.cfg.wavelength_m
        a_u = steering_vector(r, cos_steering(state.axis, state.uav_pos, state.user_pos), lam)
        a_t = steering_vector(r, cos_steering(state.axis, state.uav_pos, state.target_pos), lam)
        return a_u, a_t

    def user_channels(self, state: SlotState, r: Tensor, a_u: Tensor | None = None) -> Tensor:
        """h of eq. (7) for every UAV and user: [B, N, K_c, M]. ``a_u``: the users' steering
        vectors at r (`steering`), if the caller has them already."""
        cfg = self.cfg
        if a_u is None:
            return channel(
                state.uav_pos, state.user_pos, r, state.axis, cfg.wavelength_m, cfg.beta0
            )
        return los_channel(a_u, distance(state.uav_pos, state.user_pos), cfg.beta0)

    def antenna_positions(self, state: SlotState, ant: Tensor) -> Tensor:
        """Antenna positions [B, N, M] for the action's antenna entries
        (`AntennaReading.positions`; fixed-array schemes keep their layout)."""
        return self.layout.antennas.positions(ant, state.r)

    def evaluate(
        self,
        state: SlotState,
        r: Tensor,
        beams: Tensor | None,
        logits: Tensor,
        steering: tuple[Tensor, Tensor] | None = None,
        clutter_rcs: Tensor | None = None,
    ) -> SlotOutcome:
        """SINRs, rates and sensing of the slot for antenna positions r and the action's beam
        and power parts (as `ActionLayout.split` gives them): eqs. (6)-(16) through the beam
        reading's `decode` and the power reading's `watts`. ``steering``: `steering(state, r)`
        if the caller has it already; ``clutter_rcs`` [B, K_c]: the users' RCS, by default the
        slot's draw."""
        cfg = self.cfg
        Ks = cfg.k_targets
        a_u, a_t = self.steering(state, r) if steering is None else steering
        h = self.user_channels(state, r, a_u)
        assoc = state.assoc
        tx = assoc.serving_target
        rx = select_receiver(tx, state.uav_pos, state.target_pos, assoc.cluster_load, assoc.shared)
        scene = bistatic_scene(a_t, a_u, state.uav_pos, state.target_pos, state.user_pos, tx, rx)
        alpha = state.alpha
        w_u, w_t = self.layout.beams.decode(beams, alpha, tx, h, scene)
        p = self.layout.power.watts(logits, alpha)
        g = comm_gains(h, w_u)
        gamma = comm_sinr_of_gains(g, p[..., Ks:], alpha[..., Ks:], cfg.noise_w)
        p_t = torch.gather(p[..., :Ks], 1, tx[:, None, :]).squeeze(1)
        rcs = state.clutter_rcs if clutter_rcs is None else clutter_rcs
        sig, clut = target_sensing_gains(scene, w_t, cfg.target_rcs_m2, rcs, cfg.kappa2)
        Gamma = sensing_sinr_of_gains(sig, clut, p_t, cfg.noise_w)  # eq. 16
        # every entity's beam from every UAV [B, N, E, M]; a target's row is its transmitter's
        M = w_u.shape[-1]
        w_e = torch.zeros(*w_u.shape[:-2], Ks, M, dtype=w_u.dtype)
        w_e = w_e.scatter(1, tx[:, None, :, None].expand(-1, 1, -1, M), w_t[:, None])
        return SlotOutcome(
            user_sinr=gamma,
            user_rate=rate(gamma, cfg.bandwidth_hz),
            sensing_sinr=Gamma,
            receiver=rx,
            clutter=scene.mask,
            power=p,
            beams=torch.cat([w_e, w_u], dim=-2),
            comm_gains=g,
            sensing_gains=sig,
            clutter_gains=clut,
        )

    def objective(self, user_sinr: Tensor, sensing_sinr: Tensor) -> tuple[Tensor, Tensor]:
        """The slot's part of reward (20) that beams, power and antennas control: [...] each.

        se = sum_k log2(1 + gamma_k) (bit/s/Hz) and the sensing penalty
        f_1 sum_{ks : Gamma_ks < Gamma_thr} min(Gamma_thr / Gamma_ks, cap). Differentiable, so
        `maisac.optimise` ascends exactly what `step` rewards.
        """
        cfg = self.cfg
        se = torch.log2(1.0 + user_sinr).sum(-1)
        Gamma = sensing_sinr
        ratio = torch.clamp(cfg.gamma_thr / Gamma.clamp_min(1e-30), max=cfg.sensing_ratio_cap)
        below = Gamma < cfg.gamma_thr
        sense_pen = cfg.f1 * torch.where(below, ratio, torch.zeros_like(ratio)).sum(-1)
        return se, sense_pen

    def sensing_step_surrogate(self, Gamma: Tensor, tau: float) -> Tensor:
        """f_1 sum_ks sigma((10 log10 Gamma_thr - 10 log10 Gamma_ks) / tau) [...], tau in dB: a
        smooth stand-in for the f_1 step of reward (20) at Gamma_thr, whose gradient
        `slot_model_reward` adds with ``step_db`` = tau (model.md §10). Gamma [..., K_s]."""
        cfg = self.cfg
        db = 10.0 * torch.log10(Gamma.clamp_min(1e-30))
        return cfg.f1 * torch.sigmoid((cfg.gamma_thr_db - db) / tau).sum(-1)

    def slot_beams(self, state: SlotState, entity_beams: Tensor) -> Tensor:
        """Per-entity beams [B, N, E, M] (as `SlotOutcome.beams`) in the action's service slots
        under the slot's association: [B, N, xi, M] (`readings.slot_beams`)."""
        return slot_beams(entity_beams, state.alpha, self.cfg.xi)

    def mr_slot_beams(
        self, state: SlotState, r: Tensor, steering: tuple[Tensor, Tensor] | None = None
    ) -> Tensor:
        """Maximum-ratio beam a / sqrt(M) of each service slot toward its entity, at antenna
        positions r [B, N, M]: [B, N, xi, M] complex, zero in unoccupied slots."""
        a_u, a_t = self.steering(state, r) if steering is None else steering
        a_all = torch.cat([a_t, a_u], dim=-2)  # [B, N, E, M]
        return self.slot_beams(state, a_all / math.sqrt(self.cfg.n_antennas))

    # ------------------------------------------------------------------ the slot's reward model
    @property
    def slot_model_size(self) -> int:
        """Entries of one `slot_model` row: N E (alpha) + N K_c^2 (the users' beam gains) +
        3 K_s (the targets' signal and clutter gains, the transmitter)."""
        cfg = self.cfg
        E = cfg.k_targets + cfg.k_users
        return cfg.n_uav * E + cfg.n_uav * cfg.k_users**2 + 3 * cfg.k_targets

    def slot_model(self, state: SlotState, out: SlotOutcome) -> Tensor:
        """The slot's reward model [B, `slot_model_size`] from `evaluate`'s outcome: alpha, the
        users' beam gains, the targets' signal and clutter gains and their transmitters, flat
        (`slot_model_reward`'s input)."""
        sig = out.sensing_gains
        parts = [state.alpha, out.comm_gains, sig, out.clutter_gains]
        parts.append(state.assoc.serving_target.to(sig.dtype))
        return torch.cat([x.reshape(state.B, -1) for x in parts], dim=-1)

    def slot_model_reward(self, model: Tensor, action: Tensor, step_db: float = 0.0) -> Tensor:
        """The slot's se - sensing penalty (`objective`) as a function of the action's power
        logits, from a stored `slot_model` row (beyond the paper; model.md §10): [...] for model
        [..., `slot_model_size`] and action [..., size]. With the beams and antennas of the slot
        fixed, both SINRs are ratios of linear forms in the powers (`comm_sinr_of_gains`,
        `sensing_sinr_of_gains`), so this is the reward `step` gives for any action that differs
        from the stored one only in its power logits, and differentiable in them (the other
        entries do not enter). Any dtype. ``step_db`` > 0 adds the gradient, not the value, of
        `sensing_step_surrogate`."""
        cfg = self.cfg
        N, Ks, Kc = cfg.n_uav, cfg.k_targets, cfg.k_users
        E = Ks + Kc
        lead = model.shape[:-1]
        alpha, g, sig, clut, tx = model.split([N * E, N * Kc * Kc, Ks, Ks, Ks], dim=-1)
        alpha = alpha.reshape(*lead, N, E)
        p = self.layout.power.watts(self.layout.split(action.to(model.dtype)).logits, alpha)
        gamma = comm_sinr_of_gains(
            g.reshape(*lead, N, Kc, Kc), p[..., Ks:], alpha[..., Ks:], cfg.noise_w
        )
        p_t = torch.gather(p[..., :Ks], -2, tx.long().unsqueeze(-2)).squeeze(-2)
        Gamma = sensing_sinr_of_gains(sig, clut, p_t, cfg.noise_w)
        se, pen = self.objective(gamma, Gamma)
        value = se - pen
        if step_db > 0:
            s = self.sensing_step_surrogate(Gamma, step_db)
            value = value - (s - s.detach())
        return value


# ---------------------------------------------------------------------------------------------
# The episode's draws and the ground mobility
# ---------------------------------------------------------------------------------------------
def circle(cfg: ScenarioConfig, t: int, B: int, dtype: torch.dtype) -> Tensor:
    """The fixed circle of schemes 3 and 4 at slot t: [B, N, 3] (`circle_positions`)."""
    pos = circle_positions(
        t,
        cfg.n_uav,
        radius=cfg.circle_radius_m,
        height=cfg.circle_height_m,
        speed=cfg.v_max_m,
        centre=cfg.area_m / 2,
        dtype=dtype,
    )
    return pos.expand(B, -1, -1).clone()


def _initial_uavs(cfg: ScenarioConfig, rng: np.random.Generator, dtype) -> np.ndarray:
    """UAVs uniform in the flight box, at least D_0 apart (rejection), or on the circle."""
    if cfg.fixed_trajectory:
        return circle(cfg, 0, 1, dtype)[0].numpy()
    N, A = cfg.n_uav, cfg.area_m
    uav = np.empty((N, 3))
    for n in range(N):
        for _ in range(10_000):
            cand = np.array(
                [rng.uniform(0, A), rng.uniform(0, A), rng.uniform(cfg.z_min_m, cfg.z_max_m)]
            )
            if n == 0 or np.min(np.linalg.norm(uav[:n] - cand, axis=1)) >= cfg.d0_m:
                break
        uav[n] = cand
    return uav


def _draw_copy(cfg: ScenarioConfig, rng: np.random.Generator, dtype) -> dict[str, np.ndarray]:
    """One copy's initial layout and episode randomness, drawn in a fixed order."""
    N, Kc, Ks, T, A = cfg.n_uav, cfg.k_users, cfg.k_targets, cfg.episode_slots, cfg.area_m
    uav = _initial_uavs(cfg, rng, dtype)
    # Users: Gaussian hotspots (or uniform); targets uniform (Reading).
    users = np.zeros((Kc, 3))
    if cfg.user_layout == "hotspots":
        centres = rng.uniform(0, A, size=(cfg.n_hotspots, 2))
        which = rng.integers(0, cfg.n_hotspots, size=Kc)
        users[:, :2] = np.clip(centres[which] + rng.normal(0, cfg.hotspot_sigma_m, (Kc, 2)), 0, A)
    else:
        users[:, :2] = rng.uniform(0, A, size=(Kc, 2))
    targets = np.zeros((Ks, 3))
    targets[:, :2] = rng.uniform(0, A, size=(Ks, 2))
    n_resample = T // cfg.user_resample_slots + 1
    std = math.radians(cfg.attitude_std_deg)
    return {
        "uav": uav,
        "users": users,
        "targets": targets,
        "speed": rng.uniform(0, cfg.user_speed_max, size=(n_resample, Kc + Ks)),
        "heading": rng.uniform(-math.pi, math.pi, size=(n_resample, Kc + Ks)),
        "attitude": rng.normal(0.0, std, size=(T + 1, N, 3)),
        "clutter_rcs": rng.exponential(cfg.clutter_rcs_mean_m2, size=(T + 1, Kc))
        if cfg.clutter_rcs_mean_m2 > 0
        else np.zeros((T + 1, Kc)),
    }


@dataclass(frozen=True)
class EpisodeDraw:
    """B copies' initial layout and the whole episode's randomness, drawn at reset so that
    stepping needs no per-copy Python work and copy b depends only on its own generator."""

    uav: Tensor
    """[B, N, 3] initial UAV positions"""
    users: Tensor
    """[B, K_c, 3] initial user positions"""
    targets: Tensor
    """[B, K_s, 3] initial target positions"""
    speed: Tensor
    """[B, T // T_resample + 1, K_s + K_c] ground speeds, one draw per resample"""
    heading: Tensor
    """[B, T // T_resample + 1, K_s + K_c] ground headings, one draw per resample"""
    attitude: Tensor
    """[B, T + 1, N, 3] roll, pitch, yaw of every slot"""
    clutter_rcs: Tensor
    """[B, T + 1, K_c] the users' clutter RCS of every slot"""

    @classmethod
    def draw(
        cls, cfg: ScenarioConfig, rngs: list[np.random.Generator], dtype: torch.dtype
    ) -> EpisodeDraw:
        """One draw per generator (copy b from ``rngs[b]``), in a fixed order."""
        draws = [_draw_copy(cfg, rng, dtype) for rng in rngs]
        return cls(
            **{
                f.name: torch.as_tensor(np.stack([d[f.name] for d in draws]), dtype=dtype)
                for f in fields(cls)
            }
        )


def ground_velocity(cfg: ScenarioConfig, draw: EpisodeDraw, t: int) -> Tensor:
    """Ground entities' (x, y) velocity from the draw in force at slot t: [B, K_s + K_c, 2]."""
    i = t // cfg.user_resample_slots
    s, h = draw.speed[:, i], draw.heading[:, i]
    return torch.stack([s * torch.cos(h), s * torch.sin(h)], dim=-1)


def move_ground(cfg: ScenarioConfig, state: SlotState) -> tuple[Tensor, Tensor, Tensor]:
    """One slot (1 s) of straight motion, reflected at the area edge (model.md §1): the
    targets' and users' new positions and the ground velocity after the reflections."""
    A = cfg.area_m
    Ks = cfg.k_targets
    pos = torch.cat([state.target_pos[..., :2], state.user_pos[..., :2]], dim=-2)
    vel = state.ground_vel
    pos = pos + vel
    low, high = pos < 0, pos > A
    pos = torch.where(low, -pos, torch.where(high, 2 * A - pos, pos)).clamp(0, A)
    vel = torch.where(low | high, -vel, vel)
    targets = torch.cat([pos[:, :Ks], torch.zeros_like(pos[:, :Ks, :1])], dim=-1)
    users = torch.cat([pos[:, Ks:], torch.zeros_like(pos[:, Ks:, :1])], dim=-1)
    return targets, users, vel
