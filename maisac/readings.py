"""How the flat action (eq. 19) is read: one small class per action part, and the layout.

The config names a reading for each part (``beam_action``, ``power_action``, ``antenna_action``,
``flight_action``; `maisac.config.CHOICES`). `ActionLayout.of` maps those names to the classes
below, once (`READINGS`, the only place a reading's name is looked at); the environment, the
heuristic and the optimiser then call the reading objects. Each reading knows its size in the
action, how its entries decode into the slot's physical quantity (beams, powers, antenna
positions, the velocity command) and what its heuristic (or zero) action is.

Layout of the action (docs/model.md §7), per UAV in this order: velocity (3), antennas
(`AntennaReading.per_uav`), then xi service slots of `BeamReading.per_slot` beam reals followed
by `PowerReading.per_slot` power logits; UAV blocks follow each other; then
`PowerReading.at_end` power logits (one per ground entity, targets then users, with
``power_action='entity'``). Slot i of a UAV serves its i-th served entity (targets first, then
users, by index; `slot_of`).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import torch
from torch import Tensor

from maisac.antenna import aperture_action, aperture_positions, ma_action, ma_positions
from maisac.channel import slnr_beams, split_power, wmmse_beams
from maisac.config import ScenarioConfig
from maisac.sensing import BistaticScene, clutter_aware_beam

__all__ = [
    "ActionLayout",
    "ActionParts",
    "READINGS",
    "BeamReading",
    "WmmseBeams",
    "SlnrBeams",
    "AbsoluteBeams",
    "PowerReading",
    "EntityPower",
    "SlotPower",
    "AntennaReading",
    "FixedAntennas",
    "CandidateAntennas",
    "PositionAntennas",
    "ApertureAntennas",
    "FlightReading",
    "AbsoluteFlight",
    "ResidualFlight",
    "slot_of",
    "slot_beams",
]


LayoutScore = Callable[[Tensor], Tensor]
"""The slot's score of candidate layouts: [B, C, N, M] metres -> [B, C] (higher is better)."""


def slot_of(alpha: Tensor) -> Tensor:
    """Slot i of UAV n serves its i-th served entity (targets first, then users, by index): the
    slot index of every (UAV, entity) pair [..., N, E] for the association alpha [..., N, E]
    (< xi by the load cap; 0 where unserved)."""
    return (alpha.cumsum(-1) - 1).clamp(min=0).long()


def slot_beams(entity_beams: Tensor, alpha: Tensor, xi: int) -> Tensor:
    """Arrange per-entity beams [B, N, E, M] (UAV n's beam toward entity e, targets first) into
    the action's service slots: [B, N, xi, M], slot i of UAV n holding the beam of its i-th
    served entity under alpha [B, N, E], zero in unoccupied slots."""
    M = entity_beams.shape[-1]
    idx = torch.where(alpha.bool(), slot_of(alpha), torch.full_like(alpha.long(), xi))
    ext = entity_beams.new_zeros(*entity_beams.shape[:-2], xi + 1, M)
    ext.scatter_(-2, idx.unsqueeze(-1).expand(*idx.shape, M), entity_beams)
    return ext[..., :xi, :]


# ---------------------------------------------------------------------------------------------
# Beams
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class BeamReading(ABC):
    """Where the slot's unit beams come from (``beam_action``; eq. 19, model.md §7, §10)."""

    cfg: ScenarioConfig

    @property
    def closed_form_iters(self) -> int | None:
        """The weighted-MMSE iterations of the reading's closed-form user beams (0: the SLNR
        beams), None where the action holds the beams."""
        return None

    @property
    @abstractmethod
    def per_slot(self) -> int:
        """Beam reals per service slot."""

    @abstractmethod
    def split(self, slots: Tensor) -> Tensor | None:
        """The action's beams [..., N, xi, M] complex from its slot entries [..., N, xi, per
        slot entries], or None when the reading has none in the action."""

    @abstractmethod
    def join(self, beams: Tensor | None) -> list[Tensor]:
        """Inverse of `split`: the beam entries of each slot, [..., N, xi, k] pieces."""

    @abstractmethod
    def decode(
        self,
        beams: Tensor | None,
        alpha: Tensor,
        tx: Tensor,
        h: Tensor,
        scene: BistaticScene,
        power: Tensor,
    ) -> tuple[Tensor, Tensor, Tensor]:
        """The slot's unit beams and powers from the action's beams (as `split` gives them),
        the association alpha [B, N, E], the targets' transmitters tx [B, K_s], the user
        channels h [B, N, K_c, M], the slot's `BistaticScene` and the power reading's watts
        ``power`` [B, N, E] (`PowerReading.watts`): w_users [B, N, K_c, M] (UAV n's beam toward
        user k, used where n serves k), w_targets [B, K_s, M] (the transmitter's beam toward
        each target) and the watts [B, N, E] the slot radiates (``power`` itself, unless the
        reading shares the users' part out itself, as `WmmseBeams` does; each UAV's sum is
        kept)."""

    @abstractmethod
    def heuristic(self, mr_beams: Callable[[], Tensor]) -> Tensor | None:
        """The heuristic's beam entries, given the maximum-ratio slot beams at the fixed layout
        (called only where the reading has beams in the action)."""


class SlnrBeams(BeamReading):
    """``beam_action='slnr'`` (beyond the paper; the default until 2026-12-22): no beam in the
    action; each user gets its UAV's signal-to-leakage-and-noise beam (`channel.slnr_beams`) and
    each target the clutter-aware transmit beam (`sensing.clutter_aware_beam`), both for an
    equal power split; the power is the power reading's."""

    per_slot = 0

    def split(self, slots: Tensor) -> None:
        return None

    def join(self, beams: Tensor | None) -> list[Tensor]:
        return []

    def decode(self, beams, alpha, tx, h, scene, power):
        cfg = self.cfg
        p_eq = cfg.p_max_w / alpha.sum(-1).clamp_min(1)  # [B, N], equal split
        w_users = slnr_beams(h, p_eq.unsqueeze(-1), cfg.noise_w)  # one solve a UAV
        p_t = torch.gather(p_eq, 1, tx)
        w_t = clutter_aware_beam(
            scene, p_t, cfg.target_rcs_m2, cfg.clutter_rcs_mean_m2, cfg.kappa2, cfg.noise_w
        )
        return w_users, w_t, power

    def heuristic(self, mr_beams: Callable[[], Tensor]) -> None:
        return None

    @property
    def closed_form_iters(self) -> int | None:
        return 0


class WmmseBeams(SlnrBeams):
    """``beam_action='wmmse'`` (the default, beyond the paper; model.md §10): no beam in the
    action. Each target gets the clutter-aware transmit beam and the watts of the power reading
    (as under 'slnr'). Each UAV's users share the rest of its budget, and get their beams, from
    ``wmmse_iters`` iterations of weighted-MMSE precoding (`channel.wmmse_beams`) started from
    the SLNR beams at the power reading's split, user k weighted in the weighted sum rate by
    mu_k = p_k / (the UAV's user watts / its user count): 1 at the equal split, so the power
    logits steer the precoder (a user's logit raises its weight) and set the targets' power.
    With ``wmmse_iters=0`` it is 'slnr' exactly. The iterations run in float64 whatever the
    physics' dtype."""

    @property
    def closed_form_iters(self) -> int | None:
        return self.cfg.wmmse_iters

    def decode(self, beams, alpha, tx, h, scene, power):
        cfg = self.cfg
        Ks = cfg.k_targets
        w_slnr, w_t, _ = super().decode(beams, alpha, tx, h, scene, power)
        if cfg.wmmse_iters == 0:
            return w_slnr, w_t, power
        a_u = alpha[..., Ks:].to(power.dtype)
        p_u = power[..., Ks:] * a_u  # [B, N, K_c] the logits' watts of each served user
        budget = p_u.sum(-1)  # [B, N]
        mean = budget / a_u.sum(-1).clamp_min(1)
        mean = torch.where(mean > 0, mean, torch.ones_like(mean))  # no user: no weight to set
        weight = (p_u / mean.unsqueeze(-1)).sum(-2)  # [B, K_c], each user has one UAV
        live = a_u > 0
        root = torch.sqrt(torch.where(live, p_u, torch.ones_like(p_u))) * a_u
        v0 = w_slnr * root.unsqueeze(-1).to(w_slnr.dtype)
        # in float64 whatever the physics' dtype: at these SINRs (1e4 and more) float32 rounds
        # the MSE weights 1 / e_k = T_k / (T_k - |c_kk|^2) too coarsely
        c128, f64 = torch.complex128, torch.float64
        w, p_new = wmmse_beams(
            h.to(c128),
            v0.to(c128),
            a_u.to(f64),
            budget.to(f64),
            weight.to(f64),
            cfg.noise_w,
            cfg.wmmse_iters,
        )
        w, p_new = w.to(w_slnr.dtype), p_new.to(power.dtype)
        # unit beams everywhere: a pair the iterations dropped (or not served) keeps its SLNR one
        w_users = torch.where((p_new > 0).unsqueeze(-1), w, w_slnr)
        return w_users, w_t, torch.cat([power[..., :Ks], p_new], dim=-1)


class AbsoluteBeams(BeamReading):
    """``beam_action='absolute'`` (the paper's action): slot i's 2M reals (M real parts, then M
    imaginary parts) are the beam of the UAV's i-th entity, normalised to unit norm. The
    heuristic's are maximum ratio at the fixed layout."""

    @property
    def per_slot(self) -> int:
        return 2 * self.cfg.n_antennas

    def split(self, slots: Tensor) -> Tensor:
        M = self.cfg.n_antennas
        return torch.complex(slots[..., :M], slots[..., M : 2 * M])

    def join(self, beams: Tensor | None) -> list[Tensor]:
        return [beams.real, beams.imag]

    def decode(self, beams, alpha, tx, h, scene, power):
        Ks = self.cfg.k_targets
        slot = slot_of(alpha)
        M = beams.shape[-1]
        w = torch.gather(beams, -2, slot.unsqueeze(-1).expand(*slot.shape, M))
        w = w / torch.sqrt(w.abs().square().sum(-1, keepdim=True) + 1e-12)
        w_t = torch.gather(w[..., :Ks, :], 1, tx[:, None, :, None].expand(-1, 1, -1, M)).squeeze(1)
        return w[..., Ks:, :], w_t, power

    def heuristic(self, mr_beams: Callable[[], Tensor]) -> Tensor:
        return mr_beams()


# ---------------------------------------------------------------------------------------------
# Power
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PowerReading(ABC):
    """Where the power logits live (``power_action``). Either way each UAV's P_max is split by a
    softmax of the logits over the entities it serves (`channel.split_power`, eqs. 8, 17a)."""

    cfg: ScenarioConfig
    per_slot = 0
    """Logits per service slot."""

    @property
    def at_end(self) -> int:
        """Logits after the UAV blocks."""
        return 0

    @property
    @abstractmethod
    def shape(self) -> tuple[int, ...]:
        """The logits' shape for one action."""

    @abstractmethod
    def split(self, slots: Tensor, tail: Tensor) -> Tensor:
        """The logits from the slot entries [..., N, xi, k] and the entries after the UAV
        blocks [..., at_end]."""

    def join_slots(self, logits: Tensor) -> list[Tensor]:
        """The logit entries of each slot, [..., N, xi, per_slot] pieces."""
        return []

    def join_end(self, flat: Tensor, logits: Tensor) -> Tensor:
        """The UAV blocks [..., N per-UAV entries] with the logits after them."""
        return flat

    @abstractmethod
    def per_pair(self, logits: Tensor, alpha: Tensor) -> Tensor:
        """The logit of every (UAV, entity) pair [..., N, E] under alpha [..., N, E]."""

    def watts(self, logits: Tensor, alpha: Tensor) -> Tensor:
        """Watts of every (UAV, entity) pair [..., N, E] (`split_power`, eqs. 8, 17a)."""
        return split_power(self.per_pair(logits, alpha), alpha, self.cfg.p_max_w)

    def zero(self, B: int, dtype: torch.dtype, device: torch.device | str = "cpu") -> Tensor:
        """The zero logits [B, *shape] on ``device``: an equal split (the heuristic's)."""
        return torch.zeros(B, *self.shape, dtype=dtype, device=device)

    def encode(self, watts: Tensor, alpha: Tensor) -> Tensor:
        """Logits [B, *shape], each in [-1, 1], whose split comes nearest to ``watts`` [B, N, E]
        (> 0 where served) in log ratio: log p minus its mean over the UAV's served entities,
        clamped to [-1, 1] (a softmax of bounded logits spans ratios up to e^2 only)."""
        served = alpha.bool()
        lp = torch.log(torch.where(served, watts, 1.0).clamp_min(torch.finfo(watts.dtype).tiny))
        n = served.sum(-1, keepdim=True).clamp_min(1)
        mean = (lp * served).sum(-1, keepdim=True) / n
        return self._from_pairs(((lp - mean) * served).clamp(-1.0, 1.0), alpha)

    @abstractmethod
    def _from_pairs(self, pair_logits: Tensor, alpha: Tensor) -> Tensor:
        """Inverse of `per_pair` on the served pairs: [B, N, E] -> [B, *shape]."""


class EntityPower(PowerReading):
    """``power_action='entity'`` (the default, beyond the paper): one logit per ground entity
    (targets then users) after the UAV blocks, used by whichever UAV serves it."""

    @property
    def at_end(self) -> int:
        return self.cfg.k_targets + self.cfg.k_users

    @property
    def shape(self) -> tuple[int, ...]:
        return (self.at_end,)

    def split(self, slots: Tensor, tail: Tensor) -> Tensor:
        return tail

    def join_end(self, flat: Tensor, logits: Tensor) -> Tensor:
        return torch.cat([flat, logits], dim=-1)

    def per_pair(self, logits: Tensor, alpha: Tensor) -> Tensor:
        return logits.unsqueeze(-2).expand(*alpha.shape)

    def _from_pairs(self, pair_logits: Tensor, alpha: Tensor) -> Tensor:
        return (pair_logits * alpha).sum(-2)  # each entity has one UAV


class SlotPower(PowerReading):
    """``power_action='slot'`` (the paper's action): one logit per service slot of each UAV, slot
    i being its i-th entity, so a logit's entity changes whenever the association does."""

    per_slot = 1

    @property
    def shape(self) -> tuple[int, ...]:
        return (self.cfg.n_uav, self.cfg.xi)

    def split(self, slots: Tensor, tail: Tensor) -> Tensor:
        return slots[..., -1]

    def join_slots(self, logits: Tensor) -> list[Tensor]:
        return [logits.unsqueeze(-1)]

    def per_pair(self, logits: Tensor, alpha: Tensor) -> Tensor:
        return torch.gather(logits, -1, slot_of(alpha))

    def _from_pairs(self, pair_logits: Tensor, alpha: Tensor) -> Tensor:
        xi = self.cfg.xi
        idx = torch.where(alpha.bool(), slot_of(alpha), torch.full_like(alpha.long(), xi))
        out = pair_logits.new_zeros(*alpha.shape[:-1], xi + 1)
        return out.scatter(-1, idx, pair_logits)[..., :xi]


# ---------------------------------------------------------------------------------------------
# Antennas
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class AntennaReading(ABC):
    """What the antenna entries mean (``antenna_action``; model.md §3, §10). Fixed-array
    schemes hold their layout whatever the entries say."""

    cfg: ScenarioConfig
    per_uav = 0
    """Antenna entries per UAV."""

    @property
    def searches_layout(self) -> bool:
        """Whether the entries move the antennas (an MA scheme and a reading with entries)."""
        return self.cfg.uses_ma and self.per_uav > 0

    def positions(self, ant: Tensor, held: Tensor, score: LayoutScore | None = None) -> Tensor:
        """Antenna positions [B, N, M] for the entries ``ant`` [B, N, per_uav]; ``held``: the
        layout the arrays hold (a copy of it on fixed-array schemes, whatever the entries);
        ``score``: the slot's score of candidate layouts, for a reading that chooses among
        them (`CandidateAntennas`; without it that reading keeps ``held``)."""
        if not self.cfg.uses_ma:
            return held.clone()  # the fixed layout, set at reset (a copy: info keeps it)
        return self._positions(ant, held, score)

    @abstractmethod
    def _positions(self, ant: Tensor, held: Tensor, score: LayoutScore | None) -> Tensor:
        """`positions` on a movable-antenna scheme."""

    def encode(self, r: Tensor) -> Tensor:
        """The entries [..., N, per_uav] whose `positions` are the layout r [..., N, M]."""
        return r.new_zeros(*r.shape[:-1], 0)

    def heuristic(self, fa_r: Tensor, B: int) -> Tensor:
        """The entries [B, N, per_uav] of the fixed half-wavelength layout fa_r [M]."""
        return fa_r.new_zeros(B, self.cfg.n_uav, 0)


class FixedAntennas(AntennaReading):
    """``antenna_action='fixed'`` (the default, beyond the paper): no entries; every array holds
    the lambda/2 layout."""

    def _positions(self, ant, held, score):
        return held.clone()


class CandidateAntennas(AntennaReading):
    """``antenna_action='candidates'`` (beyond the paper; model.md §10): no entries. Each slot
    the arrays take the best of ``antenna_candidates`` uniform spacings
    (`antenna.aperture_positions` at evenly spaced actions, from the lambda/2 array to the
    whole segment) by the slot's ``score`` (`maisac.scenario.SlotPhysics.layout_score`: the
    objective at the equal split, with the beam reading's beams, the clutter at its mean RCS):
    first one spacing for all arrays, then ``antenna_sweeps`` passes UAV by UAV, each array's
    spacing chosen with the others held. The lambda/2 array is among the first candidates and
    each later choice keeps the current spacing among its own, so the chosen layout never
    scores below the fixed array's. Without a score (the slot's reward model, which stores the
    layout chosen at the step) the held layout stays."""

    def candidates(self, dtype: torch.dtype, device: torch.device | str = "cpu") -> Tensor:
        """[C, M] the uniform layouts an array chooses among (the lambda/2 array first), on
        ``device``."""
        cfg = self.cfg
        a = torch.linspace(-1.0, 1.0, cfg.antenna_candidates, dtype=dtype, device=device)
        return aperture_positions(a, cfg.n_antennas, cfg.d_off_m, cfg.d_min_m)

    def _positions(self, ant, held, score):
        if score is None:
            return held.clone()
        cfg = self.cfg
        B, N, M = held.shape
        fam = self.candidates(held.dtype, held.device)  # [C, M]
        C = fam.shape[0]
        rows = torch.arange(B, device=held.device)
        common = fam[None, :, None, :].expand(B, C, N, M)  # one spacing for every array
        cur = common[rows, score(common).argmax(-1)]  # the lambda/2 array among them
        for _ in range(cfg.antenna_sweeps):
            for n in range(N):
                cand = cur.unsqueeze(1).expand(B, C, N, M).clone()
                cand[:, :, n] = fam
                cur = cand[rows, score(cand).argmax(-1)]
        return cur


class PositionAntennas(AntennaReading):
    """``antenna_action='positions'`` (the paper's action): M reals per UAV, each antenna's place
    through `antenna.ma_positions` (17c, 17d)."""

    @property
    def per_uav(self) -> int:
        return self.cfg.n_antennas

    def _positions(self, ant, held, score):
        return ma_positions(ant, self.cfg.d_off_m, self.cfg.d_min_m)

    def encode(self, r: Tensor) -> Tensor:
        return ma_action(r, self.cfg.d_off_m, self.cfg.d_min_m)

    def heuristic(self, fa_r: Tensor, B: int) -> Tensor:
        return self.encode(fa_r).expand(B, self.cfg.n_uav, -1)  # the zero action


class ApertureAntennas(AntennaReading):
    """``antenna_action='aperture'``: one real per UAV sets the spacing of a uniform array, from
    the fixed lambda/2 array (-1) to the whole segment (+1), `antenna.aperture_positions`."""

    per_uav = 1

    def _positions(self, ant, held, score):
        cfg = self.cfg
        return aperture_positions(ant[..., 0], cfg.n_antennas, cfg.d_off_m, cfg.d_min_m)

    def encode(self, r: Tensor) -> Tensor:
        return aperture_action(r, self.cfg.d_off_m, self.cfg.d_min_m)[..., None]

    def heuristic(self, fa_r: Tensor, B: int) -> Tensor:
        return fa_r.new_full((B, self.cfg.n_uav, 1), -1.0)  # the narrowest


# ---------------------------------------------------------------------------------------------
# Flight
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class FlightReading(ABC):
    """What the velocity entries (3 per UAV) mean (``flight_action``; model.md §7, §10). The
    flight map (`flight.fly`, 17e-17i) takes the command this gives."""

    cfg: ScenarioConfig

    @abstractmethod
    def command(
        self,
        vel: Tensor,
        heuristic: Callable[[], Tensor],
        ascent: Callable[[], Tensor] | None = None,
    ) -> Tensor:
        """The velocity command v [B, N, 3] for the entries ``vel``, given the heuristic's own
        command (`ScenarioCore.heuristic_velocity`) and the one-step model's ascent
        (`ScenarioCore.ascent_velocity`), each called only if needed."""

    @abstractmethod
    def heuristic(
        self,
        heuristic: Callable[[], Tensor],
        B: int,
        dtype: torch.dtype,
        device: torch.device | str = "cpu",
    ) -> Tensor:
        """The entries [B, N, 3] (on ``device``) under which the UAVs fly the heuristic's
        command."""

    @property
    @abstractmethod
    def scale(self) -> float:
        """s in command = offset + s a (`offset`): the command is affine in the entries."""

    @abstractmethod
    def offset(
        self,
        heuristic: Callable[[], Tensor],
        B: int,
        dtype: torch.dtype,
        device: torch.device | str = "cpu",
    ) -> Tensor:
        """[B, N, 3] (on ``device``), the command at the zero entries: command(a) = offset +
        `scale` a."""


class AbsoluteFlight(FlightReading):
    """``flight_action='absolute'`` (the paper's action): v = a."""

    def command(self, vel, heuristic, ascent=None):
        return vel

    @property
    def scale(self) -> float:
        return 1.0

    def offset(self, heuristic, B, dtype, device="cpu"):
        return torch.zeros(B, self.cfg.n_uav, 3, dtype=dtype, device=device)

    def heuristic(self, heuristic, B, dtype, device="cpu"):
        return heuristic()


class ResidualFlight(FlightReading):
    """``flight_action='residual'`` (beyond the paper; the default until 2026-12-23): v = h + s a,
    the heuristic's command h corrected by the action, weighted by s = ``flight_residual_scale``;
    a zero action flies as the heuristic does."""

    def command(self, vel, heuristic, ascent=None):
        return heuristic() + self.cfg.flight_residual_scale * vel

    @property
    def scale(self) -> float:
        return self.cfg.flight_residual_scale

    def offset(self, heuristic, B, dtype, device="cpu"):
        return heuristic().to(dtype)

    def heuristic(self, heuristic, B, dtype, device="cpu"):
        return torch.zeros(B, self.cfg.n_uav, 3, dtype=dtype, device=device)


class AscentFlight(ResidualFlight):
    """``flight_action='ascent'`` (the default, beyond the paper; model.md §10): v = h + u* + s a,
    the heuristic's command h, the velocity u* in [-1, 1]^3 per UAV that Adam finds on the
    flight's one-step model (`ScenarioCore.ascent_velocity`), and the action's correction s a;
    a zero action flies h + u*."""

    def command(self, vel, heuristic, ascent=None):
        if ascent is None:
            raise ValueError("flight_action='ascent': the command needs the ascent velocity")
        return heuristic() + ascent() + self.cfg.flight_residual_scale * vel

    def offset(self, heuristic, B, dtype, device="cpu"):
        raise NotImplementedError("flight_action='ascent' has no fixed offset (its u* is searched)")


READINGS: dict[str, dict[str, type]] = {
    "beam_action": {"wmmse": WmmseBeams, "slnr": SlnrBeams, "absolute": AbsoluteBeams},
    "power_action": {"entity": EntityPower, "slot": SlotPower},
    "antenna_action": {
        "fixed": FixedAntennas,
        "candidates": CandidateAntennas,
        "positions": PositionAntennas,
        "aperture": ApertureAntennas,
    },
    "flight_action": {
        "absolute": AbsoluteFlight,
        "residual": ResidualFlight,
        "ascent": AscentFlight,
    },
}
"""Config field -> reading name -> class: the one place the names are read."""


# ---------------------------------------------------------------------------------------------
# The layout
# ---------------------------------------------------------------------------------------------
class ActionParts(NamedTuple):
    """An action split into its parts (eq. 19; `ActionLayout.split`)."""

    velocity: Tensor
    """[..., N, 3] in [-1, 1]"""
    antennas: Tensor
    """[..., N, `AntennaReading.per_uav`] in [-1, 1]"""
    beams: Tensor | None
    """[..., N, xi, M] complex (not yet normalised), or None when the beam reading has none in the
    action"""
    logits: Tensor
    """power logits [..., `PowerReading.shape`]"""


@dataclass(frozen=True)
class ActionLayout:
    """The flat action vector (eq. 19) and its four readings (module docstring). Build it from a
    config with `ActionLayout.of`."""

    n_uav: int
    xi: int
    beams: BeamReading
    power: PowerReading
    antennas: AntennaReading
    flight: FlightReading

    @classmethod
    def of(cls, cfg: ScenarioConfig) -> ActionLayout:
        """The layout of ``cfg``'s readings (`READINGS`)."""
        made = {name: READINGS[name][getattr(cfg, name)](cfg) for name in READINGS}
        return cls(
            cfg.n_uav,
            cfg.xi,
            beams=made["beam_action"],
            power=made["power_action"],
            antennas=made["antenna_action"],
            flight=made["flight_action"],
        )

    @property
    def per_slot(self) -> int:
        return self.beams.per_slot + self.power.per_slot

    @property
    def per_uav(self) -> int:
        return 3 + self.antennas.per_uav + self.xi * self.per_slot

    @property
    def size(self) -> int:
        return self.n_uav * self.per_uav + self.power.at_end

    def split(self, action: Tensor) -> ActionParts:
        """[..., size] -> `ActionParts` (velocity, antennas, beams or None, logits)."""
        N, xi = self.n_uav, self.xi
        lead = action.shape[:-1]
        a = action[..., : N * self.per_uav].reshape(*lead, N, self.per_uav)
        A = self.antennas.per_uav
        slots = a[..., 3 + A :].reshape(*lead, N, xi, self.per_slot)
        logits = self.power.split(slots, action[..., N * self.per_uav :])
        return ActionParts(a[..., :3], a[..., 3 : 3 + A], self.beams.split(slots), logits)

    def join(self, vel: Tensor, ant: Tensor, beams: Tensor | None, logits: Tensor) -> Tensor:
        """Inverse of `split`: the parts (as `split` returns them) -> flat [..., size]."""
        lead = vel.shape[:-2]
        per = self.beams.join(beams) + self.power.join_slots(logits)
        slots = torch.cat(per, dim=-1) if per else vel.new_zeros(*lead, self.n_uav, self.xi, 0)
        flat = torch.cat([vel, ant, slots.flatten(-2)], dim=-1).flatten(-2)
        return self.power.join_end(flat, logits)

    def slot_entries(self) -> Tensor:
        """[size] bool: every entry but the velocity (what `SlotPhysics.slot_model_reward`
        depends on: the beams, power logits and antenna entries decide only the slot's own
        reward). On the CPU, as `logit_entries`: facts of the layout."""
        vel = torch.arange(self.per_uav, device="cpu") < 3
        known = torch.ones(self.size, dtype=torch.bool, device="cpu")
        known[: self.n_uav * self.per_uav] = ~vel.repeat(self.n_uav)
        return known

    def logit_entries(self) -> Tensor:
        """[size] bool: the power-logit entries."""
        N, xi, cpu = self.n_uav, self.xi, {"dtype": torch.float64, "device": "cpu"}
        zero = torch.zeros(N, xi, self.beams.per_slot // 2, **cpu)
        beams = self.beams.split(torch.cat([zero, zero], dim=-1))
        ones = torch.ones(self.power.shape, **cpu)
        f = torch.zeros(N, 3 + self.antennas.per_uav, **cpu)
        return self.join(f[:, :3], f[:, 3:], beams, ones) > 0
