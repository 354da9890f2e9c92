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
from collections.abc import Callable
from dataclasses import dataclass, fields, replace
from typing import NamedTuple

import numpy as np
import torch
from torch import Tensor

from maisac.antenna import cos_steering, fa_positions, steering_vector
from maisac.assoc import AssocResult
from maisac.channel import channel, comm_gains, comm_sinr_of_gains, distance, los_channel, rate
from maisac.config import ScenarioConfig
from maisac.flight import circle_positions, fly
from maisac.readings import ActionLayout, slot_beams
from maisac.sensing import (
    bistatic_scene,
    select_receiver,
    sensing_sinr_of_gains,
    target_sensing_gains,
)

__all__ = [
    "SlotState",
    "SlotGeometry",
    "SlotOutcome",
    "SlotPhysics",
    "EpisodeDraw",
    "circle",
    "ground_velocity",
    "move_ground",
]


class SlotGeometry(NamedTuple):
    """What the part of a slot's reward (20) that beams, power and antennas control depends on,
    besides the action (`SlotState.geometry`): the positions, the array axes, the layout the
    arrays hold, the association, each target's transmitter and receiver and the users' clutter
    RCS. `SlotPhysics.evaluate_geometry` gives the slot's outcome from it for any action, so it
    is the slot's reward model (`SlotPhysics.slot_model`, flat). Shapes [B, ...]."""

    uav_pos: Tensor
    """[B, N, 3] metres"""
    user_pos: Tensor
    """[B, K_c, 3] metres"""
    target_pos: Tensor
    """[B, K_s, 3] metres"""
    axis: Tensor
    """[B, N, 3] the compensated array axes (eq. 5)"""
    r: Tensor
    """[B, N, M] metres, the layout the arrays hold (what fixed-array schemes use)"""
    alpha: Tensor
    """[B, N, E] the entity association, targets then users"""
    tx: Tensor
    """[B, K_s] long, each target's transmitter (its associated UAV)"""
    rx: Tensor
    """[B, K_s] long, each target's receiver (`maisac.sensing.select_receiver`)"""
    clutter_rcs: Tensor
    """[B, K_c] m^2, the users' clutter RCS drawn for the slot"""

    @property
    def B(self) -> int:
        return self.uav_pos.shape[0]

    def tile(self, copies: int) -> SlotGeometry:
        """``copies`` copies of the whole batch, copy-major: row c B + b is row b."""
        return SlotGeometry(*(x.repeat(copies, *(1,) * (x.dim() - 1)) for x in self))

    def flat(self) -> Tensor:
        """[B, S] float64: every field flattened, in field order (`SlotPhysics.slot_model`)."""
        f64 = torch.float64
        return torch.cat([x.reshape(self.B, -1).to(f64) for x in self], dim=-1)

    @staticmethod
    def sizes(cfg: ScenarioConfig) -> list[int]:
        """The reals of each field of one copy, in field order."""
        N, Kc, Ks, M = cfg.n_uav, cfg.k_users, cfg.k_targets, cfg.n_antennas
        return [3 * N, 3 * Kc, 3 * Ks, 3 * N, N * M, N * (Ks + Kc), Ks, Ks, Kc]

    @classmethod
    def unflat(cls, flat: Tensor, cfg: ScenarioConfig) -> SlotGeometry:
        """Inverse of `flat` for rows [B, S] of ``cfg``'s scenario (in their dtype)."""
        N, Kc, Ks, M = cfg.n_uav, cfg.k_users, cfg.k_targets, cfg.n_antennas
        shapes = [(N, 3), (Kc, 3), (Ks, 3), (N, 3), (N, M), (N, Ks + Kc), (Ks,), (Ks,), (Kc,)]
        parts = flat.split(cls.sizes(cfg), dim=-1)
        x = [p.reshape(flat.shape[0], *shape) for p, shape in zip(parts, shapes, strict=True)]
        x[6], x[7] = x[6].round().long(), x[7].round().long()
        return cls(*x)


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

    def receivers(self) -> Tensor:
        """[B, K_s] long: each target's receiving UAV (`maisac.sensing.select_receiver`)."""
        a = self.assoc
        return select_receiver(
            a.serving_target, self.uav_pos, self.target_pos, a.cluster_load, a.shared
        )

    def geometry(self, rx: Tensor | None = None, r: Tensor | None = None) -> SlotGeometry:
        """The slot's `SlotGeometry`; ``rx``: `receivers` if the caller has them already;
        ``r``: the layout to record in it (default: the held one, ``self.r``)."""
        return SlotGeometry(
            uav_pos=self.uav_pos,
            user_pos=self.user_pos,
            target_pos=self.target_pos,
            axis=self.axis,
            r=self.r if r is None else r,
            alpha=self.alpha,
            tx=self.assoc.serving_target,
            rx=self.receivers() if rx is None else rx,
            clutter_rcs=self.clutter_rcs,
        )

    def repeat_each(self, copies: int) -> SlotState:
        """Every copy repeated ``copies`` times in a row (row b * copies + c is copy b): a state
        on which `SlotPhysics.evaluate` scores ``copies`` actions of each slot at once."""
        if copies < 1:
            raise ValueError(f"copies: must be >= 1, got {copies}")
        return self._map(lambda x: x.repeat_interleave(copies, dim=0))

    def _map(self, fn) -> SlotState:
        """The state with ``fn`` applied to every tensor, the association's included."""

        def rep(x):
            return fn(x) if isinstance(x, Tensor) else x

        assoc = AssocResult(**{f: rep(v) for f, v in vars(self.assoc).items()})
        tensors = {f.name: rep(getattr(self, f.name)) for f in fields(self) if f.name != "assoc"}
        return replace(self, **tensors, assoc=assoc)

    def expand(self, b: int, copies: int) -> SlotState:
        """Copy b's slot, repeated ``copies`` times (expanded views, not copies of the tensors):
        a state on which `SlotPhysics.evaluate` scores ``copies`` actions of that slot at once."""
        if not 0 <= b < self.B:
            raise ValueError(f"b: must be in [0, {self.B}), got {b}")
        if copies < 1:
            raise ValueError(f"copies: must be >= 1, got {copies}")
        return self._map(lambda x: x[b : b + 1].expand(copies, *x.shape[1:]))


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


def equal_split_sinr_db(cfg: ScenarioConfig, out: SlotOutcome) -> Tensor:
    """Every entity's SINR of a slot's outcome in dB, targets first as Gamma_s / Gamma_thr,
    then users as gamma_k (eqs. 11, 16; -inf for an unserved user): [B, K_s + K_c]. The
    observation's part under ``observation_features='sinr'`` when ``out`` is the outcome at the
    equal split (`maisac.observation.equal_power_sinr_db`)."""
    sinr = torch.cat([out.sensing_sinr / cfg.gamma_thr, out.user_sinr], dim=-1)
    return 10.0 * torch.log10(sinr)


class SlotPhysics:
    """The physics of one slot under a config's action readings (`ActionLayout.of`)."""

    def __init__(
        self,
        config: ScenarioConfig,
        dtype: torch.dtype = torch.float64,
        device: torch.device | str = "cpu",
    ):
        self.cfg = config
        self.dtype = dtype
        self.device = torch.device(device)
        """where the physics' own tensors are made (the states it is given must be there too)"""
        self.layout = ActionLayout.of(config)
        self.fa_r = fa_positions(config.n_antennas, config.d_min_m, dtype=dtype, device=device)
        """[M] the fixed half-wavelength layout"""
        self._closed_form: SlotPhysics | None = None  # `layout_score`'s, made when needed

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
        (`AntennaReading.positions`, with `layout_score` for a reading that chooses among
        candidate layouts; fixed-array schemes keep their layout)."""
        return self.choose_layout(state, ant)[0]

    def choose_layout(self, state: SlotState, ant: Tensor) -> tuple[Tensor, Tensor | None]:
        """`antenna_positions`, and where the layout was chosen by `layout_score` with this
        reading's own beams, the equal-split SINRs of the chosen layout that the score computed
        (`equal_split_sinr_db` [B, K_s + K_c]; what `maisac.observation.equal_power_sinr_db`
        computes for the observation, so the step need not compute it twice); else None."""
        scored: list[tuple[Tensor, Tensor]] = []  # each score call's candidates and SINRs

        def score(r: Tensor) -> Tensor:
            value, sinr_db = self._score_layouts(state, r)
            scored.append((r, sinr_db))
            return value

        r = self.layout.antennas.positions(ant, state.r, score=score)
        if not scored or not self._scores_own_beams:
            return r, None
        cands, sinr_db = scored[-1]  # the chosen layout is one of the last call's candidates
        hit = (cands == r.unsqueeze(1)).flatten(2).all(-1)  # [B, C]
        if not bool(hit.any(-1).all()):
            return r, None
        return r, sinr_db[torch.arange(r.shape[0], device=r.device), hit.int().argmax(-1)]

    @property
    def _scores_own_beams(self) -> bool:
        """Whether `layout_score` scores with this reading's own beams."""
        own = self.layout.beams.closed_form_iters
        iters = self.cfg.antenna_score_iters
        return own is not None and (iters is None or iters == own)

    def _scorer(self) -> SlotPhysics:
        """The physics `layout_score` scores with when not this reading's own beams: the
        closed-form 'wmmse' reading with `antenna_score_iters` iterations."""
        if self._closed_form is None:
            cfg = self.cfg
            iters = cfg.wmmse_iters if cfg.antenna_score_iters is None else cfg.antenna_score_iters
            score_cfg = cfg.replace(beam_action="wmmse", wmmse_iters=iters)
            self._closed_form = SlotPhysics(score_cfg, self.dtype, self.device)
        return self._closed_form

    def layout_score(self, state: SlotState, r: Tensor) -> Tensor:
        """The slot's objective (se - sensing penalty, `objective`) of C candidate layouts r
        [B, C, N, M] of each copy at the equal split (zero logits), with the beam reading's
        beams and the users' clutter at its mean RCS (what the transmitters know before the
        slot): [B, C]. What `readings.CandidateAntennas` maximises. A beam reading that leaves
        the beams to the action ('absolute') is scored with the default reading's closed-form
        beams ('wmmse') instead: the layout is chosen before the action's beams are known; with
        ``antenna_score_iters`` set, the 'wmmse' beams of that many iterations."""
        return self._score_layouts(state, r)[0]

    def _score_layouts(self, state: SlotState, r: Tensor) -> tuple[Tensor, Tensor]:
        """`layout_score` [B, C] and the candidates' `equal_split_sinr_db` [B, C, K_s + K_c]."""
        cfg = self.cfg
        B, C = r.shape[:2]
        scorer = self if self._scores_own_beams else self._scorer()
        view = state.repeat_each(C)
        zero = scorer.layout.power.zero(B * C, self.dtype, r.device)
        rcs = torch.full(
            (B * C, cfg.k_users), cfg.clutter_rcs_mean_m2, dtype=self.dtype, device=r.device
        )
        out = scorer.evaluate(view, r.reshape(B * C, *r.shape[2:]), None, zero, clutter_rcs=rcs)
        se, pen = scorer.objective(out.user_sinr, out.sensing_sinr)
        sinr_db = equal_split_sinr_db(cfg, out)
        return (se - pen).reshape(B, C), sinr_db.reshape(B, C, -1)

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
        and power parts (as `ActionLayout.split` gives them): `evaluate_geometry` of the
        state's `SlotGeometry`. ``steering``: `steering(state, r)` if the caller has it
        already; ``clutter_rcs`` [B, K_c]: the users' RCS, by default the slot's draw."""
        return self.evaluate_geometry(state.geometry(), r, beams, logits, steering, clutter_rcs)

    def evaluate_geometry(
        self,
        geom: SlotGeometry,
        r: Tensor,
        beams: Tensor | None,
        logits: Tensor,
        steering: tuple[Tensor, Tensor] | None = None,
        clutter_rcs: Tensor | None = None,
    ) -> SlotOutcome:
        """SINRs, rates and sensing of the slot ``geom`` (`SlotGeometry`) for antenna
        positions r [B, N, M] and the action's beam and power parts: eqs. (6)-(16) through the
        power reading's `watts` and the beam reading's `decode`. Arguments as `evaluate`."""
        cfg = self.cfg
        Ks = cfg.k_targets
        a_u, a_t = self.steering(geom, r) if steering is None else steering
        h = self.user_channels(geom, r, a_u)
        tx, rx = geom.tx, geom.rx
        scene = bistatic_scene(a_t, a_u, geom.uav_pos, geom.target_pos, geom.user_pos, tx, rx)
        alpha = geom.alpha
        p = self.layout.power.watts(logits, alpha)
        w_u, w_t, p = self.layout.beams.decode(beams, alpha, tx, h, scene, p)
        g = comm_gains(h, w_u)
        gamma = comm_sinr_of_gains(g, p[..., Ks:], alpha[..., Ks:], cfg.noise_w)
        p_t = torch.gather(p[..., :Ks], 1, tx[:, None, :]).squeeze(1)
        rcs = geom.clutter_rcs if clutter_rcs is None else clutter_rcs
        sig, clut = target_sensing_gains(scene, w_t, cfg.target_rcs_m2, rcs, cfg.kappa2)
        Gamma = sensing_sinr_of_gains(sig, clut, p_t, cfg.noise_w)  # eq. 16
        # every entity's beam from every UAV [B, N, E, M]; a target's row is its transmitter's
        M = w_u.shape[-1]
        w_e = torch.zeros(*w_u.shape[:-2], Ks, M, dtype=w_u.dtype, device=w_u.device)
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
    def geometry_size(self) -> int:
        """The reals of one `SlotGeometry` row (3N + 3K_c + 3K_s positions, 3N axes, NM antenna
        positions, N E association, 2 K_s transmitters and receivers, K_c clutter RCS)."""
        return sum(SlotGeometry.sizes(self.cfg))

    @property
    def slot_model_size(self) -> int:
        """Entries of one `slot_model` row: the slot's `SlotGeometry` (`geometry_size`), and
        with ``flight_model_weight`` > 0 the flight's one-step model after it: the next slot's
        geometry, the flight map's offset V (g F + offset) [3N] and whether the next slot is
        played (1, or 0 after the episode's last slot)."""
        G = self.geometry_size
        return G + (G + 3 * self.cfg.n_uav + 1 if self.cfg.flight_model_weight > 0 else 0)

    def flight_reward(
        self,
        here: SlotGeometry,
        nxt: SlotGeometry,
        offset: Tensor,
        vel: Tensor,
        step_db: float,
        scale: float | None = None,
        next_value: Callable[[Tensor, SlotGeometry], Tensor] | None = None,
    ) -> Tensor:
        """The flight's one-step model (beyond the paper; model.md §10): the next slot's se -
        sensing penalty [B] at the heuristic's slot decisions (equal power, the beam reading's
        beams, the layout ``nxt.r``), with the UAVs flown from ``here``'s positions by the
        velocity entries ``vel`` [B, N, 3]: displacement clip_norm(offset + V s vel, V), then
        clipped to the flight box (`maisac.flight.fly`, the step's map, with s the flight
        reading's `scale` and ``offset`` [B, N, 3] = V (g F + the reading's offset)). The rest
        of the next slot (the ground, its attitude and clutter, the association, each target's
        transmitter and receiver) is held as it came. Differentiable in ``vel``. ``scale``
        replaces s (`ScenarioCore.ascent_velocity` searches v itself, at 1). ``next_value(pos,
        geom)`` [B], if given, is added: a learned value of what follows the next slot, at the flown
        positions ``pos`` [B, N, 3] and the next slot's geometry (`ScenarioCore.flight_value`)."""
        cfg = self.cfg
        k = self.layout.flight.scale if scale is None else scale
        pos = fly(
            here.uav_pos,
            offset / cfg.v_max_m + k * vel,
            torch.zeros_like(vel),
            v_max=cfg.v_max_m,
            guidance_gain=0.0,
            area=cfg.area_m,
            z_min=cfg.z_min_m,
            z_max=cfg.z_max_m,
        )
        geom = nxt._replace(uav_pos=pos)
        logits = self.layout.power.zero(pos.shape[0], pos.dtype, pos.device)
        out = self.evaluate_geometry(geom, geom.r, None, logits)
        se, pen = self.objective(out.user_sinr, out.sensing_sinr)
        value = se - pen
        if step_db > 0:
            s = self.sensing_step_surrogate(out.sensing_sinr, step_db)
            value = value - (s - s.detach())
        if next_value is not None:
            value = value + next_value(pos, geom)
        return value

    def slot_model(self, state: SlotState, out: SlotOutcome, r: Tensor) -> Tensor:
        """The slot's reward model [B, `slot_model_size`] float64: the state's `SlotGeometry`,
        flat (`slot_model_reward`'s input); ``out``: the slot's outcome (its receivers); ``r``:
        the layout the slot used (what a reading that chose it keeps in the model)."""
        return state.geometry(out.receiver, r).flat()

    def slot_model_reward(self, model: Tensor, action: Tensor, step_db: float = 0.0) -> Tensor:
        """The slot's se - sensing penalty (`objective`) for any action, from a stored
        `slot_model` row (beyond the paper; model.md §10): [...] for model [...,
        `slot_model_size`] and action [..., size] (lead shapes broadcast). The row is the slot's
        `SlotGeometry`, and the outcome is `evaluate_geometry`'s, the same computation as
        `step`'s: the reward `step` gives for this action at that slot, differentiable in every
        entry but the velocity (`ActionLayout.slot_entries`; the velocity moves the next slot,
        not this one). With ``flight_model_weight`` w > 0 the row also holds the flight's
        one-step model, and the value adds w times `flight_reward` at the action's velocity
        (0 after the episode's last slot), differentiable in the velocity. In the model's
        dtype. ``step_db`` > 0 adds the gradient, not the value,
        of `sensing_step_surrogate`."""
        S, G, N = self.slot_model_size, self.geometry_size, self.cfg.n_uav
        lead = torch.broadcast_shapes(model.shape[:-1], action.shape[:-1])
        model = model.expand(*lead, S).reshape(-1, S)
        act = action.to(model.dtype).expand(*lead, action.shape[-1]).reshape(model.shape[0], -1)
        geom = SlotGeometry.unflat(model[:, :G], self.cfg)
        parts = self.layout.split(act)
        r = self.layout.antennas.positions(parts.antennas, geom.r)
        out = self.evaluate_geometry(geom, r, parts.beams, parts.logits)
        se, pen = self.objective(out.user_sinr, out.sensing_sinr)
        value = se - pen
        if step_db > 0:
            s = self.sensing_step_surrogate(out.sensing_sinr, step_db)
            value = value - (s - s.detach())
        if S > G:  # the flight's one-step model
            nxt = SlotGeometry.unflat(model[:, G : 2 * G], self.cfg)
            offset = model[:, 2 * G : 2 * G + 3 * N].reshape(-1, N, 3)
            live = model[:, -1]
            nxt_value = self.flight_reward(geom, nxt, offset, parts.velocity, step_db)
            value = value + self.cfg.flight_model_weight * live * nxt_value
        return value.reshape(lead)


# ---------------------------------------------------------------------------------------------
# The episode's draws and the ground mobility
# ---------------------------------------------------------------------------------------------
def circle(
    cfg: ScenarioConfig, t: int, B: int, dtype: torch.dtype, device: torch.device | str = "cpu"
) -> Tensor:
    """The fixed circle of schemes 3 and 4 at slot t: [B, N, 3] (`circle_positions`), on
    ``device``."""
    pos = circle_positions(
        t,
        cfg.n_uav,
        radius=cfg.circle_radius_m,
        height=cfg.circle_height_m,
        speed=cfg.v_max_m,
        centre=cfg.area_m / 2,
        dtype=dtype,
        device=device,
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
        cls,
        cfg: ScenarioConfig,
        rngs: list[np.random.Generator],
        dtype: torch.dtype,
        device: torch.device | str = "cpu",
    ) -> EpisodeDraw:
        """One draw per generator (copy b from ``rngs[b]``), in a fixed order, on ``device``
        (drawn by numpy, so the same on every device)."""
        draws = [_draw_copy(cfg, rng, dtype) for rng in rngs]
        stack = {f.name: np.stack([d[f.name] for d in draws]) for f in fields(cls)}
        return cls(**{k: torch.as_tensor(v, dtype=dtype, device=device) for k, v in stack.items()})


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
