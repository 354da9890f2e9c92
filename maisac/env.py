"""The paper's decision process (eqs. 18-20, model.md §7-8) as Gymnasium environments.

`MAISACEnv` is one scenario (a `gymnasium.Env`, registered as ``maisac/MAISAC-v0``);
`MAISACVectorEnv` steps B independent copies with one set of tensor operations (a
`gymnasium.vector.VectorEnv`, registered as a vector entry point of the same id). Both run the same
`ScenarioCore`, so copy b of a vector environment seeded ``s`` equals a single environment seeded
``s + b``. Every equation comes from `maisac.antenna`, `maisac.channel`, `maisac.sensing` and
`maisac.assoc`; nothing here computes physics of its own.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from torch import Tensor

from maisac.antenna import (
    aperture_positions,
    array_axis,
    cos_steering,
    fa_positions,
    ma_action,
    ma_positions,
    rotation_matrix,
    steering_vector,
)
from maisac.assoc import AssocResult, guidance_forces, make_associator
from maisac.channel import (
    channel,
    comm_gains,
    comm_sinr_of_gains,
    distance,
    los_channel,
    rate,
    slnr_beams,
    split_power,
)
from maisac.config import ScenarioConfig
from maisac.flight import circle_positions, fly
from maisac.sensing import (
    BistaticScene,
    bistatic_scene,
    clutter_aware_beam,
    select_receiver,
    sensing_sinr_of_gains,
    target_sensing_gains,
)

__all__ = [
    "MAISACEnv",
    "MAISACVectorEnv",
    "ScenarioCore",
    "ActionLayout",
    "ActionParts",
    "ENV_ID",
    "observation_parts",
]

ENV_ID = "maisac/MAISAC-v0"


# ---------------------------------------------------------------------------------------------
# Action layout (19)
# ---------------------------------------------------------------------------------------------
class ActionParts(NamedTuple):
    """An action split into its parts (eq. 19; `ActionLayout.split`)."""

    velocity: Tensor
    """[..., N, 3] in [-1, 1]"""
    antennas: Tensor
    """[..., N, M] in [-1, 1], through `ma_positions` (17c, 17d), or [..., N, 1] with
    ``antenna_action='aperture'`` (`aperture_positions`), or [..., N, 0] ('fixed')"""
    beams: Tensor | None
    """[..., N, xi, M] complex (not yet normalised), or None when the beam reading has none in the
    action (``beam_action='slnr'``)"""
    logits: Tensor
    """power logits: [..., N, xi] per service slot (``power_action='slot'``) or [..., E] per
    ground entity, targets then users (``power_action='entity'``)"""


@dataclass(frozen=True)
class ActionLayout:
    """Where each part of the flat action vector lives (eq. 19, docs/model.md).

    Per UAV, in this order: velocity (3), antenna positions (M), then xi service slots, each a
    beam (2M reals: M real parts then M imaginary parts; absent when ``beam_reals`` is False) and
    a power logit (1; absent when ``entity_power`` is True). UAV blocks follow each other. With
    ``entity_power`` the action ends with one power logit per ground entity (``n_entities``,
    targets then users). Build it from a config with `ActionLayout.of`.
    """

    n_uav: int
    n_antennas: int
    xi: int
    beam_reals: bool = True
    """True: 2M beam reals per slot (``beam_action`` 'absolute' or 'mr_residual')."""
    entity_power: bool = False
    """True: power logits per entity at the end (``power_action='entity'``), none per slot."""
    n_entities: int = 0
    """K_s + K_c, the number of entity power logits (used only with ``entity_power``)."""
    n_antenna_reals: int | None = None
    """Antenna entries per UAV: M (None; ``antenna_action='positions'``), 1 ('aperture') or 0
    ('fixed')."""

    @property
    def per_antennas(self) -> int:
        return self.n_antennas if self.n_antenna_reals is None else self.n_antenna_reals

    @classmethod
    def of(cls, cfg: ScenarioConfig) -> ActionLayout:
        """The layout of ``cfg``'s readings (``beam_action``, ``power_action``)."""
        return cls(
            cfg.n_uav,
            cfg.n_antennas,
            cfg.xi,
            beam_reals=cfg.beam_action != "slnr",
            entity_power=cfg.power_action == "entity",
            n_entities=cfg.k_targets + cfg.k_users,
            n_antenna_reals={"positions": None, "aperture": 1, "fixed": 0}[cfg.antenna_action],
        )

    @property
    def per_slot(self) -> int:
        return (2 * self.n_antennas if self.beam_reals else 0) + (0 if self.entity_power else 1)

    @property
    def per_uav(self) -> int:
        return 3 + self.per_antennas + self.xi * self.per_slot

    @property
    def size(self) -> int:
        return self.n_uav * self.per_uav + (self.n_entities if self.entity_power else 0)

    def split(self, action: Tensor) -> ActionParts:
        """[..., size] -> `ActionParts` (velocity, antennas, beams or None, logits)."""
        M, xi, N = self.n_antennas, self.xi, self.n_uav
        lead = action.shape[:-1]
        a = action[..., : N * self.per_uav].reshape(*lead, N, self.per_uav)
        A = self.per_antennas
        vel = a[..., :3]
        ant = a[..., 3 : 3 + A]
        slots = a[..., 3 + A :].reshape(*lead, N, xi, self.per_slot)
        beams = None
        if self.beam_reals:
            beams = torch.complex(slots[..., :M], slots[..., M : 2 * M])
        if self.entity_power:
            logits = action[..., N * self.per_uav :]
        else:
            logits = slots[..., -1]
        return ActionParts(vel, ant, beams, logits)

    def slot_only(self) -> Tensor:
        """[size] bool: the entries whose effect ends with the slot (beam reals and power
        logits: they change the slot's reward and nothing of the next state), as opposed to the
        velocity and the antennas, which also move the next state."""
        return self._entries(beams=True)

    def logit_entries(self) -> Tensor:
        """[size] bool: the power-logit entries (what `ScenarioCore.slot_model_reward` depends
        on)."""
        return self._entries(beams=False)

    def _entries(self, beams: bool) -> Tensor:
        """[size] bool: the power logits, and the beam reals if ``beams``."""
        N, xi = self.n_uav, self.xi
        f = torch.zeros(N, 3 + self.per_antennas, dtype=torch.float64)
        w = None
        if self.beam_reals:
            part = torch.full((N, xi, self.n_antennas), float(beams), dtype=torch.float64)
            w = torch.complex(part, part)
        logits = torch.ones(self.n_entities if self.entity_power else (N, xi), dtype=torch.float64)
        return self.join(f[:, :3], f[:, 3:], w, logits) > 0

    def join(self, vel: Tensor, ant: Tensor, beams: Tensor | None, logits: Tensor) -> Tensor:
        """Inverse of `split`: the parts (as `split` returns them) -> flat [..., size]."""
        lead = vel.shape[:-2]
        per: list[Tensor] = []
        if self.beam_reals:
            per += [beams.real, beams.imag]
        if not self.entity_power:
            per.append(logits.unsqueeze(-1))
        slots = torch.cat(per, dim=-1) if per else vel.new_zeros(*lead, self.n_uav, self.xi, 0)
        flat = torch.cat([vel, ant, slots.flatten(-2)], dim=-1).flatten(-2)
        if self.entity_power:
            flat = torch.cat([flat, logits], dim=-1)
        return flat


def observation_parts(cfg: ScenarioConfig) -> tuple[tuple[str, int], ...]:
    """The parts of the state (18) in their order, with their sizes (`ScenarioCore.observation`
    builds them and checks each size against this table; MAISACEnv's docstring scales them)."""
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


# ---------------------------------------------------------------------------------------------
# The batched scenario
# ---------------------------------------------------------------------------------------------
class ScenarioCore:
    """State and dynamics of B independent copies of one scenario, stepped with tensor ops.

    Each copy b owns a numpy Generator; at reset it draws its initial layout and the whole
    episode's randomness (attitudes, clutter RCS, mobility resamples), so that stepping needs no
    per-copy Python work and copy b depends only on its own generator.
    """

    def __init__(self, config: ScenarioConfig, num_envs: int, dtype: torch.dtype = torch.float64):
        if num_envs < 1:
            raise ValueError(f"num_envs: must be >= 1, got {num_envs}")
        if dtype not in (torch.float32, torch.float64):
            raise ValueError(f"dtype: must be torch.float32 or torch.float64, got {dtype}")
        self.cfg = config
        self.B = num_envs
        self.dtype = dtype
        self.layout = ActionLayout.of(config)
        self.associator = make_associator(config)
        self.fa_r = fa_positions(config.n_antennas, config.d_min_m, dtype=dtype)
        self.obs_size = sum(size for _, size in observation_parts(config))
        self._slot_only = self.layout.slot_only()  # reward_action_grad's known entries
        self.t = 0
        self._ready = False
        self.reward_gradient = False
        """True: `step`'s info also holds ``reward_action_grad`` (`reward_action_grad`)."""
        self.report_slot_model = False
        """True: `step`'s info also holds ``slot_model`` (`slot_model_reward`'s input)."""
        self.reward_grad_step_db = 0.0
        """The scale, in dB, of the logistic through which `reward_action_grad` sees the
        sensing term's step at Gamma_thr (model.md §10); 0: the exact gradient of (20), which
        the step does not enter."""

    # ------------------------------------------------------------------ reset
    def _draw_episode(self, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """One copy's initial layout and episode randomness, drawn in a fixed order."""
        cfg = self.cfg
        N, Kc, Ks, T, A = cfg.n_uav, cfg.k_users, cfg.k_targets, cfg.episode_slots, cfg.area_m
        # UAVs: uniform in the flight box, at least D_0 apart (rejection), or on the circle.
        if cfg.fixed_trajectory:
            uav = self._circle(0, 1)[0].numpy()
        else:
            uav = np.empty((N, 3))
            for n in range(N):
                for _ in range(10_000):
                    cand = np.array(
                        [
                            rng.uniform(0, A),
                            rng.uniform(0, A),
                            rng.uniform(cfg.z_min_m, cfg.z_max_m),
                        ]
                    )
                    if n == 0 or np.min(np.linalg.norm(uav[:n] - cand, axis=1)) >= cfg.d0_m:
                        break
                uav[n] = cand
        # Users: Gaussian hotspots (or uniform); targets uniform (Reading).
        users = np.zeros((Kc, 3))
        if cfg.user_layout == "hotspots":
            centres = rng.uniform(0, A, size=(cfg.n_hotspots, 2))
            which = rng.integers(0, cfg.n_hotspots, size=Kc)
            users[:, :2] = np.clip(
                centres[which] + rng.normal(0, cfg.hotspot_sigma_m, (Kc, 2)), 0, A
            )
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

    def reset(self, rngs: list[np.random.Generator]) -> None:
        """Reset every copy (all copies share the slot counter, so a reset is always global)."""
        if len(rngs) != self.B:
            raise ValueError(f"rngs: need {self.B} generators, got {len(rngs)}")
        draws = [self._draw_episode(rng) for rng in rngs]
        t = lambda k: torch.as_tensor(np.stack([d[k] for d in draws]), dtype=self.dtype)  # noqa: E731
        self.uav_pos = t("uav")
        self.user_pos = t("users")
        self.target_pos = t("targets")
        self.speed = t("speed")
        self.heading = t("heading")
        self.attitude = t("attitude")
        self.clutter_rcs = t("clutter_rcs")
        self.ground_vel = self._velocity(0)
        self.r = self.fa_r.expand(self.B, self.cfg.n_uav, -1).clone()
        self.t = 0
        self.associator.reset()
        self._ready = True
        self._update_slot()

    # ------------------------------------------------------------------ dynamics
    def _circle(self, t: int, B: int) -> Tensor:
        """The fixed circle of schemes 3 and 4 at slot t: [B, N, 3] (`circle_positions`)."""
        cfg = self.cfg
        pos = circle_positions(
            t,
            cfg.n_uav,
            radius=cfg.circle_radius_m,
            height=cfg.circle_height_m,
            speed=cfg.v_max_m,
            centre=cfg.area_m / 2,
            dtype=self.dtype,
        )
        return pos.expand(B, -1, -1).clone()

    def _velocity(self, t: int) -> Tensor:
        """Ground entities' (x, y) velocity from the draw in force at slot t: [B, K_s + K_c, 2]."""
        i = t // self.cfg.user_resample_slots
        s, h = self.speed[:, i], self.heading[:, i]
        return torch.stack([s * torch.cos(h), s * torch.sin(h)], dim=-1)

    def _move_ground(self) -> None:
        """One slot (1 s) of straight motion, reflected at the area edge (model.md §1)."""
        A = self.cfg.area_m
        Ks = self.cfg.k_targets
        pos = torch.cat([self.target_pos[..., :2], self.user_pos[..., :2]], dim=-2)
        vel = self.ground_vel
        pos = pos + vel
        low, high = pos < 0, pos > A
        pos = torch.where(low, -pos, torch.where(high, 2 * A - pos, pos)).clamp(0, A)
        vel = torch.where(low | high, -vel, vel)
        self.target_pos = torch.cat([pos[:, :Ks], torch.zeros_like(pos[:, :Ks, :1])], dim=-1)
        self.user_pos = torch.cat([pos[:, Ks:], torch.zeros_like(pos[:, Ks:, :1])], dim=-1)
        self.ground_vel = vel

    def _update_slot(self) -> None:
        """Attitude, compensated axis, association and guidance for the current slot."""
        att = self.attitude[:, self.t]  # [B, N, 3] roll, pitch, yaw
        self.R = rotation_matrix(att[..., 0], att[..., 1], att[..., 2])
        self.axis = array_axis(self.R, self.cfg.iota_rad, self.cfg.array_compensation)
        self.assoc: AssocResult = self.associator.step(
            self.t, self.uav_pos, self.user_pos, self.target_pos
        )

    # ------------------------------------------------------------------ observation (18)
    def steering(self, r: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """Steering vectors of every UAV toward users [B,N,Kc,M] and targets [B,N,Ks,M]."""
        r = self.r if r is None else r
        lam = self.cfg.wavelength_m
        a_u = steering_vector(r, cos_steering(self.axis, self.uav_pos, self.user_pos), lam)
        a_t = steering_vector(r, cos_steering(self.axis, self.uav_pos, self.target_pos), lam)
        return a_u, a_t

    def user_channels(self, r: Tensor | None = None, a_u: Tensor | None = None) -> Tensor:
        """h of eq. (7) for every UAV and user: [B, N, K_c, M]. ``a_u``: the users' steering
        vectors at r (`steering`), if the caller has them already."""
        r = self.r if r is None else r
        cfg = self.cfg
        if a_u is None:
            return channel(self.uav_pos, self.user_pos, r, self.axis, cfg.wavelength_m, cfg.beta0)
        return los_channel(a_u, distance(self.uav_pos, self.user_pos), cfg.beta0)

    def observation(self) -> np.ndarray:
        """The state (18), scaled to order one: [B, obs_size] float32 (table in MAISACEnv)."""
        cfg = self.cfg
        A = cfg.area_m
        a_u, a_t = self.steering()
        h = self.user_channels(a_u=a_u) * (cfg.z_min_m / math.sqrt(cfg.beta0))  # |h| <= 1
        alpha = torch.cat([self.assoc.alpha_targets, self.assoc.alpha_users], dim=-1)
        F = self.assoc.guidance
        F = F / (1.0 + torch.linalg.vector_norm(F, dim=-1, keepdim=True))
        scale = torch.tensor([A, A, cfg.z_max_m], dtype=self.dtype)
        B = self.B
        parts = [
            torch.view_as_real(h).movedim(-1, -4).reshape(B, -1),
            torch.view_as_real(a_t).movedim(-1, -4).reshape(B, -1),
            (self.uav_pos / scale).reshape(B, -1),
            (self.user_pos[..., :2] / A).reshape(B, -1),
            (self.target_pos[..., :2] / A).reshape(B, -1),
            (self.r / cfg.d_off_m).reshape(B, -1),
            alpha.reshape(B, -1).to(self.dtype),
            F.reshape(B, -1),
            self.axis[..., :2].reshape(B, -1),
            torch.full((B, 1), self.t / cfg.episode_slots, dtype=self.dtype),
        ]
        if cfg.observation_features == "sinr":
            parts.append(self.equal_power_sinr_db() / 20.0)
        sizes = [x.shape[-1] for x in parts]
        if sizes != [size for _, size in observation_parts(cfg)]:  # one table, checked each call
            raise RuntimeError(f"observation: parts of sizes {sizes} differ from the table")
        # Every part lies in [-1, 1] by construction; the clamp only absorbs rounding.
        return torch.cat(parts, dim=-1).clamp(-1.0, 1.0).to(torch.float32).numpy()

    def equal_power_sinr_db(self) -> Tensor:
        """Every entity's SINR in the coming slot under the zero action's power split (equal
        power) and beams, at the current antenna positions, with every user's clutter RCS at
        its mean: [B, K_s + K_c] dB, targets first as Gamma_s / Gamma_thr, then users as
        gamma_k (eqs. 11, 16; -inf for an unserved user). The observation's extra part under
        ``observation_features='sinr'``: what the heuristic's split would give each entity, a
        function of what the state (18) already holds (model.md §10)."""
        cfg = self.cfg
        _, _, beams, logits = self.layout.split(self.heuristic_action())
        mean_rcs = torch.full((self.B, cfg.k_users), cfg.clutter_rcs_mean_m2, dtype=self.dtype)
        out = self.evaluate(self.r, beams, logits, clutter_rcs=mean_rcs)
        sinr = torch.cat([out["sensing_sinr"] / cfg.gamma_thr, out["user_sinr"]], dim=-1)
        return 10.0 * torch.log10(sinr)

    # ------------------------------------------------------------------ one slot
    def _alpha(self) -> Tensor:
        """The entity association alpha [B, N, E], E = K_s + K_c (targets then users)."""
        return torch.cat([self.assoc.alpha_targets, self.assoc.alpha_users], dim=-1)

    def _slot_of(self, alpha: Tensor) -> Tensor:
        """Slot i of UAV n serves its i-th served entity (targets first, then users, by index):
        the slot index of every (UAV, entity) pair [B, N, E] (< xi by the load cap; 0 where
        unserved)."""
        return (alpha.cumsum(-1) - 1).clamp(min=0).long()

    def entity_power(self, logits: Tensor, alpha: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """Watts of every (UAV, entity) pair [B, N, E] and alpha [B, N, E] for the action's power
        logits: per slot [B, N, xi] (slot i's logit goes to UAV n's i-th entity) or per entity
        [B, E] (entity e's logit goes to whichever UAV serves it), by the layout. Each UAV's
        P_max is split by a softmax of ``power_logit_scale`` times the logits over the entities
        it serves (`split_power`, eqs. 8, 17a). ``alpha``: the association (default the
        slot's; `slot_model_reward` passes a stored one)."""
        alpha = self._alpha() if alpha is None else alpha
        if self.layout.entity_power:
            lg = logits.unsqueeze(-2).expand(*alpha.shape)
        else:
            lg = torch.gather(logits, -1, self._slot_of(alpha))
        return split_power(self.cfg.power_logit_scale * lg, alpha, self.cfg.p_max_w), alpha

    def service_beams(
        self,
        r: Tensor,
        beams: Tensor | None,
        steering: tuple[Tensor, Tensor],
        h: Tensor,
        scene: BistaticScene,
    ) -> tuple[Tensor, Tensor]:
        """The unit beams of the slot by ``cfg.beam_action`` (eq. 19, docs/model.md).

        'absolute' (the paper's action): slot i's 2M action reals are the beam of the UAV's i-th
        entity; 'mr_residual': the maximum-ratio beam toward that entity plus the reals / sqrt(M)
        (`mr_slot_beams`); both normalised to unit norm. 'slnr': no beam in the action; users get
        the SLNR beam of their UAV (`channel.slnr_beams`) and targets the clutter-aware transmit
        beam (`sensing.clutter_aware_beam`), both computed for an equal power split.

        Inputs: antenna positions r [B, N, M], the action's beams [B, N, xi, M] (None for
        'slnr'), ``steering(r)``, the user channels h [B, N, K_c, M] at r, the slot's
        `BistaticScene`. Returns w_users [B, N, K_c, M] (UAV n's beam toward user k, used where
        n serves k) and w_targets [B, K_s, M] (the transmitter's beam toward each target).
        """
        cfg = self.cfg
        Ks = cfg.k_targets
        tx = self.assoc.serving_target
        if cfg.beam_action == "slnr":
            alpha = self._alpha()
            p_eq = cfg.p_max_w / alpha.sum(-1).clamp_min(1)  # [B, N], equal split
            p_u = p_eq.unsqueeze(-1).expand(*h.shape[:-1])
            w_users = slnr_beams(h, p_u, cfg.noise_w)
            p_t = torch.gather(p_eq, 1, tx)
            w_t = clutter_aware_beam(
                scene, p_t, cfg.target_rcs_m2, cfg.clutter_rcs_mean_m2, cfg.kappa2, cfg.noise_w
            )
            return w_users, w_t
        if cfg.beam_action == "mr_residual":
            beams = self.mr_slot_beams(r, steering) + beams / math.sqrt(cfg.n_antennas)
        slot = self._slot_of(self._alpha())
        M = beams.shape[-1]
        w = torch.gather(beams, -2, slot.unsqueeze(-1).expand(*slot.shape, M))
        w = w / torch.sqrt(w.abs().square().sum(-1, keepdim=True) + 1e-12)
        w_t = torch.gather(w[..., :Ks, :], 1, tx[:, None, :, None].expand(-1, 1, -1, M)).squeeze(1)
        return w[..., Ks:, :], w_t

    def evaluate(
        self,
        r: Tensor,
        beams: Tensor | None,
        logits: Tensor,
        steering: tuple[Tensor, Tensor] | None = None,
        clutter_rcs: Tensor | None = None,
    ) -> dict[str, Tensor]:
        """SINRs, rates and sensing of the current slot for antenna positions r and the action's
        beam and power parts (as `ActionLayout.split` gives them). ``steering``: `steering(r)` if
        the caller has it already; ``clutter_rcs`` [B, K_c]: the users' RCS, by default the
        slot's draw."""
        cfg = self.cfg
        Ks = cfg.k_targets
        a_u, a_t = self.steering(r) if steering is None else steering
        h = self.user_channels(r, a_u)
        tx = self.assoc.serving_target
        rx = select_receiver(
            tx, self.uav_pos, self.target_pos, self.assoc.cluster_load, self.assoc.shared
        )
        scene = bistatic_scene(a_t, a_u, self.uav_pos, self.target_pos, self.user_pos, tx, rx)
        w_u, w_t = self.service_beams(r, beams, (a_u, a_t), h, scene)
        p, alpha = self.entity_power(logits)
        g = comm_gains(h, w_u)
        gamma = comm_sinr_of_gains(g, p[..., Ks:], alpha[..., Ks:], cfg.noise_w)
        p_t = torch.gather(p[..., :Ks], 1, tx[:, None, :]).squeeze(1)
        rcs = self.clutter_rcs[:, self.t] if clutter_rcs is None else clutter_rcs
        sig, clut = target_sensing_gains(scene, w_t, cfg.target_rcs_m2, rcs, cfg.kappa2)
        Gamma = sensing_sinr_of_gains(sig, clut, p_t, cfg.noise_w)  # eq. 16 (target_sensing_sinr)
        clutter = scene.mask
        # every entity's beam from every UAV [B, N, E, M]; a target's row is its transmitter's
        w_e = torch.zeros(*w_u.shape[:-2], Ks, w_u.shape[-1], dtype=w_u.dtype)
        w_e = w_e.scatter(1, tx[:, None, :, None].expand(-1, 1, -1, w_u.shape[-1]), w_t[:, None])
        return {
            "user_sinr": gamma,
            "user_rate": rate(gamma, cfg.bandwidth_hz),
            "sensing_sinr": Gamma,
            "receiver": rx,
            "clutter": clutter,
            "power": p,
            "beams": torch.cat([w_e, w_u], dim=-2),
            "comm_gains": g,
            "sensing_gains": sig,
            "clutter_gains": clut,
        }

    # ------------------------------------------------------------------ the slot's reward model
    @property
    def slot_model_size(self) -> int:
        """Entries of one `slot_model` row: N E (alpha) + N K_c^2 (the users' beam gains) +
        3 K_s (the targets' signal and clutter gains, the transmitter)."""
        cfg = self.cfg
        E = cfg.k_targets + cfg.k_users
        return cfg.n_uav * E + cfg.n_uav * cfg.k_users**2 + 3 * cfg.k_targets

    def slot_model(self, out: dict[str, Tensor]) -> Tensor:
        """The slot's reward model [B, `slot_model_size`] from `evaluate`'s output: alpha, the
        users' beam gains (`comm_gains`), the targets' signal and clutter gains
        (`target_sensing_gains`) and their transmitters, flat (`slot_model_reward`'s input)."""
        sig = out["sensing_gains"]
        parts = [self._alpha(), out["comm_gains"], sig, out["clutter_gains"]]
        parts.append(self.assoc.serving_target.to(sig.dtype))
        return torch.cat([x.reshape(self.B, -1) for x in parts], dim=-1)

    def slot_model_reward(self, model: Tensor, action: Tensor, step_db: float = 0.0) -> Tensor:
        """The slot's se - sensing penalty (`slot_objective`) as a function of the action's power
        logits, from a stored `slot_model` row (beyond the paper; model.md §10): [...] for model
        [..., `slot_model_size`] (`slot_model` of the slot's `evaluate`) and action
        [..., size]. With the beams and antennas of the slot fixed, both SINRs are ratios of
        linear forms in the powers (`comm_sinr_of_gains`, `sensing_sinr_of_gains`), so this is
        the reward `step` gives for any action that differs from the stored one only in its
        power logits, and differentiable in them (the other entries do not enter). Any dtype.
        ``step_db`` > 0 adds the gradient, not the value, of `sensing_step_surrogate`."""
        cfg = self.cfg
        N, Ks, Kc = cfg.n_uav, cfg.k_targets, cfg.k_users
        E = Ks + Kc
        lead = model.shape[:-1]
        alpha, g, sig, clut, tx = model.split([N * E, N * Kc * Kc, Ks, Ks, Ks], dim=-1)
        alpha = alpha.reshape(*lead, N, E)
        p, _ = self.entity_power(self.layout.split(action.to(model.dtype)).logits, alpha)
        gamma = comm_sinr_of_gains(
            g.reshape(*lead, N, Kc, Kc), p[..., Ks:], alpha[..., Ks:], cfg.noise_w
        )
        p_t = torch.gather(p[..., :Ks], -2, tx.long().unsqueeze(-2)).squeeze(-2)
        Gamma = sensing_sinr_of_gains(sig, clut, p_t, cfg.noise_w)
        se, pen = self.slot_objective({"user_sinr": gamma, "sensing_sinr": Gamma})
        value = se - pen
        if step_db > 0:
            s = self.sensing_step_surrogate(Gamma, step_db)
            value = value - (s - s.detach())
        return value

    def slot_beams(self, entity_beams: Tensor) -> Tensor:
        """Arrange per-entity beams [B, N, E, M] (UAV n's beam toward entity e, targets first, as
        `evaluate` returns them under ``"beams"``) into the action's service slots: [B, N, xi, M],
        slot i of UAV n holding the beam of its i-th served entity, zero in unoccupied slots."""
        xi, N = self.cfg.xi, self.cfg.n_uav
        M = entity_beams.shape[-1]
        alpha = self._alpha()
        idx = torch.where(alpha.bool(), self._slot_of(alpha), torch.full_like(alpha.long(), xi))
        ext = torch.zeros(self.B, N, xi + 1, M, dtype=entity_beams.dtype)
        ext.scatter_(-2, idx.unsqueeze(-1).expand(-1, -1, -1, M), entity_beams)
        return ext[..., :xi, :]

    def mr_slot_beams(self, r: Tensor, steering: tuple[Tensor, Tensor] | None = None) -> Tensor:
        """Maximum-ratio beam a / sqrt(M) of each service slot toward its entity, at antenna
        positions r [B, N, M]: [B, N, xi, M] complex, zero in unoccupied slots. ``steering``:
        `steering(r)` if the caller has it already."""
        a_u, a_t = self.steering(r) if steering is None else steering
        a_all = torch.cat([a_t, a_u], dim=-2)  # [B, N, E, M]
        return self.slot_beams(a_all / math.sqrt(self.cfg.n_antennas))

    def slot_copies(
        self, b: int, copies: int, config: ScenarioConfig | None = None
    ) -> ScenarioCore:
        """Copy b's current slot, repeated ``copies`` times: a core whose `evaluate` scores
        ``copies`` different actions of that one slot at once (the per-slot optimiser's
        candidates). ``config`` may change the reading of the action (``beam_action``,
        ``power_action``, ``antenna_action``), never the scenario. The view shares the state
        tensors (expanded, not copied) and cannot be stepped or reset.
        """
        if not self._ready:
            raise RuntimeError("reset() must be called before slot_copies()")
        if not 0 <= b < self.B:
            raise ValueError(f"b: must be in [0, {self.B}), got {b}")
        if copies < 1:
            raise ValueError(f"copies: must be >= 1, got {copies}")
        cfg = self.cfg if config is None else config
        free = {"beam_action", "power_action", "antenna_action"}
        differ = sorted(k for k, v in self.cfg.to_dict().items() if cfg.to_dict()[k] != v)
        if set(differ) - free:
            raise ValueError(f"config: may differ only in {sorted(free)}, differs in {differ}")
        view = ScenarioCore.__new__(ScenarioCore)
        view.cfg, view.B, view.dtype = cfg, copies, self.dtype
        view.layout = ActionLayout.of(cfg)
        view._slot_only, view.reward_gradient = view.layout.slot_only(), False
        view.report_slot_model = False
        view.reward_grad_step_db = self.reward_grad_step_db
        view.associator = None
        view.fa_r, view.obs_size, view.t = self.fa_r, self.obs_size, self.t

        def rep(x):
            return x[b : b + 1].expand(copies, *x.shape[1:]) if isinstance(x, Tensor) else x

        for name in (
            "uav_pos", "user_pos", "target_pos", "speed", "heading", "attitude", "clutter_rcs",
            "ground_vel", "r", "R", "axis",
        ):  # fmt: skip
            setattr(view, name, rep(getattr(self, name)))
        view.assoc = AssocResult(**{f: rep(v) for f, v in vars(self.assoc).items()})
        view._ready = False  # step() refuses a view
        return view

    def ma_or_fixed(self, ant: Tensor) -> Tensor:
        """Antenna positions [B, N, M] for an antenna action: `ma_positions` (17c, 17d) of
        [B, N, M] reals, or `aperture_positions` of [B, N, 1] (``antenna_action='aperture'``),
        for MA schemes; FA schemes keep their fixed layout and ignore the action."""
        cfg = self.cfg
        if not cfg.uses_ma or cfg.antenna_action == "fixed":
            return self.r.clone()  # the fixed layout, set at reset (a copy: info keeps it)
        if cfg.antenna_action == "aperture":
            return aperture_positions(ant[..., 0], cfg.n_antennas, cfg.d_off_m, cfg.d_min_m)
        return ma_positions(ant, cfg.d_off_m, cfg.d_min_m)

    def slot_objective(self, out: dict[str, Tensor]) -> tuple[Tensor, Tensor]:
        """The slot's part of reward (20) that beams, power and antennas control: [B] each.

        se = sum_k log2(1 + gamma_k) (bit/s/Hz) and the sensing penalty
        f_1 sum_{ks : Gamma_ks < Gamma_thr} min(Gamma_thr / Gamma_ks, cap). Differentiable, so
        `maisac.optimise` ascends exactly what `step` rewards.
        """
        cfg = self.cfg
        se = torch.log2(1.0 + out["user_sinr"]).sum(-1)
        Gamma = out["sensing_sinr"]
        ratio = torch.clamp(cfg.gamma_thr / Gamma.clamp_min(1e-30), max=cfg.sensing_ratio_cap)
        below = Gamma < cfg.gamma_thr
        sense_pen = cfg.f1 * torch.where(below, ratio, torch.zeros_like(ratio)).sum(-1)
        return se, sense_pen

    def reward_action_grad(self, action: Tensor) -> Tensor:
        """The gradient of this slot's reward (20) in the action [B, size], through the
        differentiable physics, on the entries whose effect ends with the slot
        (`ActionLayout.slot_only`: power logits, beam reals); NaN on the velocity and antenna
        entries, which also move the next state, so that no gradient of the reward alone is the
        gradient of what they decide. On the slot-only entries it is also the gradient of the
        action-value Q(s, a) (the next state does not depend on them): what the policy step of
        `maisac.sac.SACConfig.reward_grad_actor` follows (model.md §10).

        With ``reward_grad_step_db`` = tau > 0 it is the gradient of the reward plus
        -f_1 sum_ks sigma((Gamma_thr,dB - Gamma_ks,dB) / tau) (`sensing_step_surrogate`), a term
        whose value is not added (the reward is unchanged) and whose gradient stands for the
        step of f_1 that (20)'s sensing term takes where a target crosses Gamma_thr, which the
        exact gradient does not see (it is zero on either side of the step)."""
        return self._slot(action, with_grad=True)[-1]

    def sensing_step_surrogate(self, Gamma: Tensor, tau: float | None = None) -> Tensor:
        """f_1 sum_ks sigma((10 log10 Gamma_thr - 10 log10 Gamma_ks) / tau) [B], tau (dB;
        default ``reward_grad_step_db``): a smooth stand-in for the f_1 step of reward (20) at
        Gamma_thr, for `reward_action_grad`'s gradient only (model.md §10). Gamma [B, K_s]."""
        cfg = self.cfg
        tau = self.reward_grad_step_db if tau is None else tau
        db = 10.0 * torch.log10(Gamma.clamp_min(1e-30))
        return cfg.f1 * torch.sigmoid((cfg.gamma_thr_db - db) / tau).sum(-1)

    def _slot(self, action: Tensor, with_grad: bool):
        """The slot's outcome for ``action``: (velocity, antenna positions r, `evaluate`'s
        output, se, sensing penalty, `reward_action_grad` or None), all detached; one forward
        pass, and one backward when ``with_grad``."""
        a = action.detach().to(self.dtype).requires_grad_(with_grad)
        with torch.set_grad_enabled(with_grad):
            vel, ant, beams, logits = self.layout.split(a)
            r = self.ma_or_fixed(ant)
            out = self.evaluate(r, beams, logits)
            se, sense_pen = self.slot_objective(out)
            grad = None
            if with_grad:
                objective = se - sense_pen
                if self.reward_grad_step_db > 0:  # the step's stand-in: gradient only
                    objective = objective - self.sensing_step_surrogate(out["sensing_sinr"])
                (g,) = torch.autograd.grad(objective.sum(), a)
                grad = torch.where(self._slot_only, g, torch.full_like(g, torch.nan))
        out = {k: v.detach() for k, v in out.items()}
        return vel.detach(), r.detach(), out, se.detach(), sense_pen.detach(), grad

    def step(self, action: Tensor) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Apply one action [B, size] (already validated and clipped): reward of this slot, then
        flight, ground motion and the next slot's association. Returns obs, reward, truncated,
        info (arrays with a leading B axis)."""
        if not self._ready:
            raise RuntimeError("reset() must be called before step()")
        cfg = self.cfg
        vel, r, out, se, sense_pen, grad = self._slot(action, with_grad=self.reward_gradient)
        self.r = r
        Gamma = out["sensing_sinr"]
        ok = Gamma >= cfg.gamma_thr

        # Flight (17e-17i): learned velocity plus guidance, or the fixed circle.
        old = self.uav_pos
        if cfg.fixed_trajectory:
            new = self._circle(self.t + 1, self.B)
        else:
            if cfg.flight_action == "residual":  # the action corrects the heuristic's command
                vel = self.heuristic_velocity() + cfg.flight_residual_scale * vel
            new = fly(
                old,
                vel,
                self.assoc.guidance,
                v_max=cfg.v_max_m,
                guidance_gain=cfg.guidance_gain if cfg.guided else 0.0,
                area=cfg.area_m,
                z_min=cfg.z_min_m,
                z_max=cfg.z_max_m,
            )
        moved = torch.linalg.vector_norm(new - old, dim=-1)
        speed_viol = (moved > cfg.v_max_m * (1 + 1e-9)).sum(-1)
        self.uav_pos = new
        d_uav = distance(new, new)
        iu = torch.triu_indices(cfg.n_uav, cfg.n_uav, 1)
        collisions = (d_uav[:, iu[0], iu[1]] < cfg.d0_m).sum(-1)
        reward = se - sense_pen - cfg.f_col * collisions - cfg.f2 * speed_viol

        info = {
            "sum_rate_mbps": (out["user_rate"].sum(-1) / 1e6).numpy(),
            "spectral_efficiency": se.numpy(),
            "user_sinr": out["user_sinr"].numpy(),
            "sensing_sinr": Gamma.numpy(),
            "sensing_ok": ok.numpy(),
            "sensing_penalty": sense_pen.numpy(),
            "collisions": collisions.numpy(),
            "speed_violations": speed_viol.numpy(),
            "serving_user": self.assoc.serving_user.numpy(),
            "serving_target": self.assoc.serving_target.numpy(),
            "receiver": out["receiver"].numpy(),
            "power_per_uav": out["power"].sum(-1).numpy(),
            "antenna_positions": r.numpy(),
            "slot": np.full(self.B, self.t),
        }
        if grad is not None:
            info["reward_action_grad"] = grad.numpy()
        if self.report_slot_model:
            info["slot_model"] = self.slot_model(out).numpy()
        # Ground motion and the next slot.
        self.t += 1
        self._move_ground()
        if self.t % cfg.user_resample_slots == 0 and self.t < cfg.episode_slots:
            self.ground_vel = self._velocity(self.t)
        truncated = self.t >= cfg.episode_slots
        # After the last slot this gives the final observation (attitude T was drawn for it).
        self._update_slot()
        self._ready = not truncated
        obs = self.observation()
        return obs, reward.numpy(), np.full(self.B, truncated), info

    # ------------------------------------------------------------------ reference policies
    def heuristic_action(self) -> Tensor:
        """The reading's own beams, equal power, the fixed-array layout, flight along guidance.

        Beams: maximum ratio toward each served entity under ``beam_action`` 'absolute' (in the
        action) and 'mr_residual' (a zero residual); under 'slnr' the action has no beams, so the
        heuristic has the reading's SLNR and clutter-aware beams. Power logits are zero (an equal
        split). Antennas stay at the fixed-array layout; UAVs descend toward z_min and fly along
        the clustering guidance F_n (or, without clustering, toward the mean of their served
        users, through the same force law). Returns [B, size] in [-1, 1].
        """
        cfg = self.cfg
        M, xi, N = cfg.n_antennas, cfg.xi, cfg.n_uav
        beams = None
        if cfg.beam_action == "absolute":
            beams = self.mr_slot_beams(self.fa_r.expand(self.B, N, -1))
        elif cfg.beam_action == "mr_residual":  # a zero residual is maximum ratio
            zero = torch.zeros(self.B, N, xi, M, dtype=self.dtype)
            beams = torch.complex(zero, zero)
        if self.layout.entity_power:
            logits = torch.zeros(self.B, self.layout.n_entities, dtype=self.dtype)
        else:
            logits = torch.zeros(self.B, N, xi, dtype=self.dtype)
        # Antennas: the fixed-array layout (the inverse of ma_positions there is the zero
        # action; the narrowest aperture is -1).
        if cfg.antenna_action == "aperture":
            ant = torch.full((self.B, N, 1), -1.0, dtype=self.dtype)
        elif cfg.antenna_action == "fixed":
            ant = torch.zeros(self.B, N, 0, dtype=self.dtype)
        else:
            ant = ma_action(self.fa_r, cfg.d_off_m, cfg.d_min_m).expand(self.B, N, -1)
        if cfg.flight_action == "residual":  # the zero action is the heuristic's flight
            vel = torch.zeros(self.B, N, 3, dtype=self.dtype)
        else:
            vel = self.heuristic_velocity()
        act = self.layout.join(vel, ant.clamp(-1, 1), beams, logits)
        return act.clamp(-1, 1)

    def heuristic_velocity(self) -> Tensor:
        """The heuristic's velocity command [B, N, 3] in [-1, 1]: along the clustering guidance
        F_n (without clustering, toward the mean of the UAV's served users through the same
        force law, `guidance_forces`) while descending (z command -1). The flight map adds
        g F_n to it and clips the displacement to V (17i)."""
        cfg = self.cfg
        if cfg.uses_clustering:
            F = self.assoc.guidance
        else:
            alpha_u = self.assoc.alpha_users
            cnt = alpha_u.sum(-1, keepdim=True)
            mean = (alpha_u.unsqueeze(-1) * self.user_pos.unsqueeze(-3)).sum(-2) / cnt.clamp_min(1)
            mean = torch.where(cnt > 0, mean, torch.full_like(mean, torch.nan))
            F = guidance_forces(self.uav_pos, mean, cfg)
        vel = F.clone()
        vel[..., 2] = -1.0
        return vel.clamp(-1, 1)


# ---------------------------------------------------------------------------------------------
# Gymnasium front ends
# ---------------------------------------------------------------------------------------------
def _check_action(action, size: int, B: int | None) -> Tensor:
    """Shape, NaN and inf checks; finite values outside [-1, 1] are clipped."""
    a = np.asarray(action.detach().cpu() if isinstance(action, Tensor) else action)
    if not np.issubdtype(a.dtype, np.number):
        raise ValueError(f"action: must be numeric, got dtype {a.dtype}")
    want = (size,) if B is None else (B, size)
    if a.shape != want:
        raise ValueError(f"action: expected shape {want}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError("action: contains NaN or infinite values")
    a = np.clip(a.astype(np.float64), -1.0, 1.0)
    return torch.as_tensor(a if B is not None else a[None])


def _config(config: ScenarioConfig | dict | None, overrides: dict) -> ScenarioConfig:
    if config is None:
        config = ScenarioConfig()
    elif isinstance(config, dict):
        config = ScenarioConfig.from_dict(config)
    elif not isinstance(config, ScenarioConfig):
        raise ValueError(f"config: expected ScenarioConfig, dict or None, got {type(config)}")
    return config.replace(**overrides) if overrides else config


_DOC_TABLE = """
    ## Observation Space (eq. 18)

    ``Box(-1, 1, (obs_size,), float32)``; parts in this order (N UAVs, K_c users, K_s
    targets, M antennas; defaults give 397 entries):

    | part | shape | scaling |
    |---|---|---|
    | Re, Im of user channels h (7) | 2 x N x K_c x M | times z_min / sqrt(beta_0): |.| <= 1 |
    | Re, Im of steering vectors a_{n,ks} (6) | 2 x N x K_s x M | none: unit modulus |
    | UAV positions | N x 3 | x / area, y / area, z / z_max |
    | user positions (x, y) | K_c x 2 | / area |
    | target positions (x, y) | K_s x 2 | / area |
    | current antenna positions r | N x M | / D_off |
    | association alpha (targets then users) | N x (K_s + K_c) | one-hot columns |
    | guidance F_n | N x 3 | F / (1 + abs(F)) |
    | compensated array axis (x, y) | N x 2 | unit (not in the paper; shows eq. 5's effect) |
    | slot t / T | 1 | in [0, 1] (not in the paper; makes truncation observable) |
    | equal-power SINRs, targets then users | K_s + K_c | dB / 20 (only with
    ``observation_features='sinr'``, the default; not in the paper): targets' Gamma / Gamma_thr,
    users' gamma, under the zero action's power split (`ScenarioCore.equal_power_sinr_db`) |

    ## Action Space (eq. 19)

    ``Box(-1, 1, (size,), float32)``, laid out by `ActionLayout` (defaults: 21 entries). Per UAV:

    | part | size | meaning |
    |---|---|---|
    | velocity | 3 | displacement = clip_norm(V (g F_n + v), V), clipped to the box (below) |
    | antennas | M, 1 or 0 | ``antenna_action`` (below); ignored by FA schemes |
    | slot i beam | 2M | Re then Im, only with ``beam_action`` 'absolute' or 'mr_residual' |
    | slot i power logit | 1 | only with ``power_action='slot'``: the UAV's i-th entity's |

    then, with ``power_action='entity'`` (the default), one power logit per ground entity
    (K_s + K_c, targets then users), used by whichever UAV serves it. Slot i of a UAV serves its
    i-th served entity (targets first, then users, by index). Power = P_max softmax of the logits
    over the entities a UAV serves (`split_power`).

    Flight (``flight_action``): v = a ('absolute', the paper's action) or v = h + s a
    ('residual', the default): the heuristic's command h corrected by the action, weighted by
    s = ``flight_residual_scale``. Antennas (``antenna_action``): M positions through
    `ma_positions` (17c, 17d; 'positions', the paper's), one spacing of a uniform array
    (`aperture_positions`; 'aperture') or none, the lambda/2 layout ('fixed', the default).

    Beams (``beam_action``, `ScenarioCore.service_beams`): 'slnr' (the default, beyond the paper)
    puts none in the action: users get their UAV's signal-to-leakage-and-noise beam and targets
    the clutter-aware transmit beam. 'absolute' (the paper's action) normalises the slot's 2M
    reals to a unit beam; 'mr_residual' adds them / sqrt(M) to the maximum-ratio beam toward the
    slot's entity first, so a zero beam action is maximum ratio. Fixed-trajectory schemes ignore
    the velocity. A wrong shape, NaN or inf raises ``ValueError``; finite values outside
    [-1, 1] are clipped.

    ## Rewards (eq. 20)

    r = sum_k log2(1 + gamma_k) - f_1 sum_{ks: Gamma < thr} min(thr / Gamma, cap)
        - f_col (UAV pairs closer than D_0) - f_2 (speed violations; none after the clip).

    ## Starting State

    UAVs uniform in the flight box at least D_0 apart (or on the circle of schemes 3-4), users
    in Gaussian hotspots (or uniform), targets uniform, antennas at the fixed half-wavelength
    layout, association of slot 0.

    ## Episode Truncation

    After T = ``episode_slots`` slots (``truncated=True``); never terminated.

    ## Info

    ``sum_rate_mbps``, ``spectral_efficiency``, ``user_sinr`` (K_c), ``sensing_sinr`` (K_s),
    ``sensing_ok`` (K_s), ``sensing_penalty``, ``collisions``, ``speed_violations``,
    ``serving_user``, ``serving_target``, ``receiver``, ``power_per_uav`` (N),
    ``antenna_positions`` (N x M), ``slot``; with ``reward_gradient=True`` also
    ``reward_action_grad`` (the action's size): the gradient of the slot's reward in the action
    on the power-logit and beam entries, NaN on the others (`ScenarioCore.reward_action_grad`);
    with ``report_slot_model=True`` also ``slot_model`` (`ScenarioCore.slot_model_size`).

    ## Arguments

    ``config``: a `ScenarioConfig` (or dict); keyword overrides of its fields;
    ``dtype``: torch.float64 (default) or torch.float32 for the physics;
    ``reward_gradient``: report ``reward_action_grad`` in the info (default False; also an
    attribute that can be switched later, as `maisac.train` does for a learner that uses it);
    ``reward_grad_step_db``: the scale in dB of the logistic through which that gradient sees
    the sensing step at Gamma_thr (default 0: the exact gradient;
    `ScenarioCore.sensing_step_surrogate`); ``report_slot_model``: also report ``slot_model``
    (`ScenarioCore.slot_model_size` reals: the slot's association and beam gains), from which
    `MAISACEnv.slot_model_reward` gives the slot's reward under any other power logits.
"""


class MAISACEnv(gym.Env):
    """Multi-UAV movable-antenna ISAC: one centralised agent (paper Section III-B, model.md §7).

    ## Description

    N UAVs with (movable or fixed) linear arrays serve K_c moving users and sense K_s moving
    targets bistatically. Each slot the agent sets every UAV's velocity, antenna positions, one
    beam and power logit per service slot; association comes from HDBSCAN (Algorithm 1) or the
    nearest UAV, by scheme (model.md §8).
    """

    __doc__ = (__doc__ or "") + _DOC_TABLE
    metadata = {"render_modes": []}

    def __init__(
        self,
        config: ScenarioConfig | dict | None = None,
        *,
        dtype: torch.dtype = torch.float64,
        render_mode: str | None = None,
        reward_gradient: bool = False,
        reward_grad_step_db: float = 0.0,
        report_slot_model: bool = False,
        **overrides: Any,
    ):
        self.config = _config(config, overrides)
        if render_mode is not None:
            raise ValueError(
                f"render_mode: none supported (use maisac.record), got {render_mode!r}"
            )
        self.render_mode = None
        self.core = ScenarioCore(self.config, 1, dtype)
        self.reward_gradient = reward_gradient
        self.reward_grad_step_db = reward_grad_step_db
        self.report_slot_model = report_slot_model
        self.observation_space = spaces.Box(
            -1.0, 1.0, shape=(self.core.obs_size,), dtype=np.float32
        )
        self.action_space = spaces.Box(-1.0, 1.0, shape=(self.core.layout.size,), dtype=np.float32)

    @property
    def reward_gradient(self) -> bool:
        """Whether the info holds ``reward_action_grad`` (`ScenarioCore.reward_action_grad`)."""
        return self.core.reward_gradient

    @reward_gradient.setter
    def reward_gradient(self, value: bool) -> None:
        self.core.reward_gradient = bool(value)

    @property
    def report_slot_model(self) -> bool:
        """Whether the info holds ``slot_model``, the slot's reward model: with it,
        `slot_model_reward` gives this slot's reward for other power logits
        (`ScenarioCore.slot_model_reward`)."""
        return self.core.report_slot_model

    @report_slot_model.setter
    def report_slot_model(self, value: bool) -> None:
        self.core.report_slot_model = bool(value)

    def slot_model_reward(self, model, action, step_db: float = 0.0) -> Tensor:
        """`ScenarioCore.slot_model_reward`: the reward (se - sensing penalty) of the slot whose
        info held ``model`` [..., S] under ``action`` [..., A] (only its power logits enter);
        tensors or arrays, differentiable in a tensor ``action``."""
        model = torch.as_tensor(model)
        return self.core.slot_model_reward(model, torch.as_tensor(action), step_db)

    @property
    def reward_grad_step_db(self) -> float:
        """The scale (dB) of the sensing step's stand-in in ``reward_action_grad``
        (`ScenarioCore.sensing_step_surrogate`); 0: the exact gradient."""
        return self.core.reward_grad_step_db

    @reward_grad_step_db.setter
    def reward_grad_step_db(self, value: float) -> None:
        value = float(value)
        if not (math.isfinite(value) and value >= 0):
            raise ValueError(f"reward_grad_step_db: must be a finite number >= 0, got {value}")
        self.core.reward_grad_step_db = value

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.core.reset([self.np_random])
        return self.core.observation()[0], {}

    def step(self, action):
        a = _check_action(action, self.core.layout.size, None)
        obs, reward, truncated, info = self.core.step(a)
        info = {k: v[0] for k, v in info.items()}
        return obs[0], float(reward[0]), False, bool(truncated[0]), info

    def heuristic_action(self) -> np.ndarray:
        """The heuristic policy's action for the current state (see `ScenarioCore`)."""
        return self.core.heuristic_action()[0].numpy().astype(np.float32)


class MAISACVectorEnv(VectorEnv):
    """B independent copies of `MAISACEnv`, stepped together with tensor operations.

    Follows Gymnasium's vector API with ``AutoresetMode.NEXT_STEP`` (as `SyncVectorEnv`): the
    step after a truncation resets every copy (they share T) and returns the first observation
    with reward 0. ``reset(seed=s)`` seeds copy b with ``s + b``, so copy b equals
    ``MAISACEnv(config).reset(seed=s + b)`` step for step. Info values are arrays with a leading
    B axis (and Gymnasium's ``_key`` masks).
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(
        self,
        num_envs: int = 8,
        config: ScenarioConfig | dict | None = None,
        *,
        dtype: torch.dtype = torch.float64,
        **overrides: Any,
    ):
        self.config = _config(config, overrides)
        self.num_envs = num_envs
        self.core = ScenarioCore(self.config, num_envs, dtype)
        self.single_observation_space = spaces.Box(
            -1.0, 1.0, shape=(self.core.obs_size,), dtype=np.float32
        )
        self.single_action_space = spaces.Box(
            -1.0, 1.0, shape=(self.core.layout.size,), dtype=np.float32
        )
        self.observation_space = gym.vector.utils.batch_space(
            self.single_observation_space, num_envs
        )
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, num_envs)
        self._rngs: list[np.random.Generator] | None = None
        self._needs_reset = False

    def reset(self, *, seed: int | list[int] | None = None, options: dict | None = None):
        if seed is None:
            if self._rngs is None:
                self._rngs = [seeding.np_random(None)[0] for _ in range(self.num_envs)]
        else:
            seeds = [seed + b for b in range(self.num_envs)] if isinstance(seed, int) else seed
            if len(seeds) != self.num_envs:
                raise ValueError(f"seed: need {self.num_envs} seeds, got {len(seeds)}")
            self._rngs = [seeding.np_random(s)[0] for s in seeds]
        self.core.reset(self._rngs)
        self._needs_reset = False
        return self.core.observation(), {}

    def step(self, actions):
        a = _check_action(actions, self.core.layout.size, self.num_envs)
        B = self.num_envs
        if self._needs_reset:
            obs, _ = self.reset()
            z = np.zeros(B, dtype=bool)
            return obs, np.zeros(B), z, z.copy(), {}
        obs, reward, truncated, info = self.core.step(a)
        self._needs_reset = bool(truncated[0])
        info_out: dict[str, Any] = {}
        for k, v in info.items():
            info_out[k] = v
            info_out["_" + k] = np.ones(B, dtype=bool)
        return obs, reward.astype(np.float64), np.zeros(B, dtype=bool), truncated, info_out

    def heuristic_action(self) -> np.ndarray:
        """The heuristic policy's actions for the current states, [B, size]."""
        return self.core.heuristic_action().numpy().astype(np.float32)


def _register() -> None:
    if ENV_ID not in gym.registry:
        gym.register(
            id=ENV_ID,
            entry_point="maisac.env:MAISACEnv",
            vector_entry_point="maisac.env:MAISACVectorEnv",
            max_episode_steps=None,
        )


_register()
