"""The paper's decision process (eqs. 18-20, model.md §7-8) as Gymnasium environments.

`MAISACEnv` is one scenario (a `gymnasium.Env`, registered as ``maisac/MAISAC-v0``);
`MAISACVectorEnv` steps B independent copies with one set of tensor operations (a
`gymnasium.vector.VectorEnv`, registered as a vector entry point of the same id). Both run the same
`ScenarioCore`, so copy b of a vector environment seeded ``s`` equals a single environment seeded
``s + b``. The core steps a frozen `maisac.scenario.SlotState` with the slot's physics
(`maisac.scenario.SlotPhysics`), reads the action through `maisac.readings`, and observes through
`maisac.observation`; every equation comes from `maisac.antenna`, `maisac.channel`,
`maisac.sensing` and `maisac.assoc`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from torch import Tensor

from maisac.antenna import array_axis, rotation_matrix
from maisac.assoc import guidance_forces, make_associator
from maisac.channel import distance
from maisac.config import ScenarioConfig, check_device
from maisac.flight import fly
from maisac.observation import equal_power_sinr_db, observation_parts, observe
from maisac.readings import ActionLayout, ActionParts
from maisac.scenario import (
    EpisodeDraw,
    SlotGeometry,
    SlotOutcome,
    SlotPhysics,
    SlotState,
    circle,
    ground_velocity,
    move_ground,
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

IMAGINED_FIELDS = (
    "beam_action",
    "wmmse_iters",
    "antenna_action",
    "antenna_candidates",
    "antenna_sweeps",
    "antenna_score_iters",
)
"""The config fields in which a core's imagined copies (`ScenarioCore.imagine`) may differ from
it: how the imagined slots' beams and antenna positions are chosen, nothing of the scenario."""


class ScenarioCore:
    """State and dynamics of B independent copies of one scenario, stepped with tensor ops.

    At reset each copy b draws its initial layout and the whole episode's randomness from its
    own numpy Generator (`maisac.scenario.EpisodeDraw`), so that stepping needs no per-copy
    Python work and copy b depends only on its own generator. ``state`` is the current slot
    (`maisac.scenario.SlotState`), ``physics`` what a slot gives for an action
    (`maisac.scenario.SlotPhysics`), ``layout`` the action's readings (`ActionLayout`).
    ``device`` is where every tensor of the state and the physics lives (the draws are made by
    numpy, so a copy's episode is the same on every device; the clustering runs on the CPU).
    """

    def __init__(
        self,
        config: ScenarioConfig,
        num_envs: int,
        dtype: torch.dtype = torch.float64,
        device: torch.device | str = "cpu",
    ):
        if num_envs < 1:
            raise ValueError(f"num_envs: must be >= 1, got {num_envs}")
        if dtype not in (torch.float32, torch.float64):
            raise ValueError(f"dtype: must be torch.float32 or torch.float64, got {dtype}")
        self.cfg = config
        self.B = num_envs
        self.dtype = dtype
        self.device = device if isinstance(device, torch.device) else check_device(device)
        self.physics = SlotPhysics(config, dtype, self.device)
        self.layout = self.physics.layout
        self.fa_r = self.physics.fa_r
        self.associator = make_associator(config)
        self.obs_size = sum(size for _, size in observation_parts(config))
        self.t = 0
        self.draw: EpisodeDraw | None = None
        self.state: SlotState | None = None
        self._ready = False
        self._designs: dict[int, Tensor] = {}  # the ascent's Sobol designs (`_design`)
        self._layout: Tensor | None = None  # `slot_layout`'s, for the current slot
        self._layout_sinr: Tensor | None = None  # its equal-split SINRs (`choose_layout`)
        self._last_flown: Tensor | None = None  # [B, N, 3] the last slot's displacement / V
        self.flight_value: Callable[[Tensor, SlotGeometry], Tensor] | None = None
        """A value of what follows the next slot, added to `ascent_velocity`'s objective: called
        with the flown positions [S B, N, 3] and the next slot's `SlotGeometry` (its S copies of
        the B rows, copy-major), it returns [S B] in units of reward (20). None (the default):
        the one-step model alone. A research hook (`benchmarks/probes/flight_value.py`)."""

    # ------------------------------------------------------------------ reset and slots
    def reset(self, rngs: list[np.random.Generator]) -> None:
        """Reset every copy (all copies share the slot counter, so a reset is always global)."""
        if len(rngs) != self.B:
            raise ValueError(f"rngs: need {self.B} generators, got {len(rngs)}")
        self.draw = d = EpisodeDraw.draw(self.cfg, rngs, self.dtype, self.device)
        self.t = 0
        self._last_flown = None
        self.associator.reset()
        r = self.fa_r.expand(self.B, self.cfg.n_uav, -1).clone()
        self.enter_slot(d.uav, d.users, d.targets, ground_velocity(self.cfg, d, 0), r)
        self._ready = True

    def enter_slot(
        self, uav: Tensor, users: Tensor, targets: Tensor, ground_vel: Tensor, r: Tensor
    ) -> None:
        """Make slot ``t`` the current state at these positions: the slot's attitude and
        compensated axis (eq. 5), association and guidance (Algorithm 1) and clutter RCS."""
        self._layout = self._layout_sinr = None
        att = self.draw.attitude[:, self.t]  # [B, N, 3] roll, pitch, yaw
        R = rotation_matrix(att[..., 0], att[..., 1], att[..., 2])
        self.state = SlotState(
            uav_pos=uav,
            user_pos=users,
            target_pos=targets,
            ground_vel=ground_vel,
            axis=array_axis(R, self.cfg.iota_rad, self.cfg.array_compensation),
            r=r,
            assoc=self.associator.step(self.t, uav, users, targets),
            clutter_rcs=self.draw.clutter_rcs[:, self.t],
            t=self.t,
        )

    def imagine(
        self, copies: int, config: ScenarioConfig | None = None, knows_draws: bool = True
    ) -> ScenarioCore:
        """B * ``copies`` copies of the current slot that a planner may step forward without
        touching this core (row b * copies + c is copy b; `maisac.planner`).

        With ``knows_draws`` each copy knows its episode's future: the draws (the ground
        entities' motion, the attitudes, the clutter RCS) are repeated, not redrawn, and none of
        them depends on the flight. Without it the copies know only what the current slot
        shows: every later slot's attitude is zero (the draws' mean), its clutter RCS the mean,
        and the ground entities keep their current velocity through the redraws. The clustering
        is held (`HDBSCANAssociator.held`): the per-slot association and guidance follow the
        imagined UAVs, but no slot re-clusters. ``config`` (default: this core's) may differ
        from this core's in `IMAGINED_FIELDS` only, e.g. a cheaper antenna reading to score
        imagined slots with."""
        if not self._ready:
            raise RuntimeError("reset() must be called before imagine()")
        config = self.cfg if config is None else config
        changed = [
            f.name
            for f in dataclasses.fields(ScenarioConfig)
            if f.name not in IMAGINED_FIELDS
            and getattr(config, f.name) != getattr(self.cfg, f.name)
        ]
        if changed:
            raise ValueError(
                f"config: an imagined core may change {', '.join(IMAGINED_FIELDS)} only, "
                f"not {', '.join(changed)}"
            )
        out = ScenarioCore(config, self.B * copies, self.dtype, self.device)
        d = self.draw if knows_draws else self._nominal_draw()
        out.draw = EpisodeDraw(
            **{
                f.name: getattr(d, f.name).repeat_interleave(copies, dim=0)
                for f in dataclasses.fields(EpisodeDraw)
            }
        )
        out.t = self.t
        out.associator = self.associator.held(copies)
        out.state = self.state.repeat_each(copies)
        out._ready = True
        return out

    def _nominal_draw(self) -> EpisodeDraw:
        """The episode's draws with every slot after the current one at what the current slot
        shows (`imagine` without ``knows_draws``): zero attitude, the mean clutter RCS, and
        each ground entity's current velocity in every later redraw."""
        d, t, cfg = self.draw, self.t, self.cfg
        attitude = d.attitude.clone()
        attitude[:, t + 1 :] = 0.0
        rcs = d.clutter_rcs.clone()
        rcs[:, t + 1 :] = cfg.clutter_rcs_mean_m2
        v = self.state.ground_vel  # [B, K_s + K_c, 2]
        speed, heading = d.speed.clone(), d.heading.clone()
        later = t // cfg.user_resample_slots + 1
        speed[:, later:] = torch.linalg.vector_norm(v, dim=-1).unsqueeze(1)
        heading[:, later:] = torch.atan2(v[..., 1], v[..., 0]).unsqueeze(1)
        return dataclasses.replace(
            d, attitude=attitude, clutter_rcs=rcs, speed=speed, heading=heading
        )

    def slot_layout(self, ant: Tensor) -> Tensor:
        """The antenna positions [B, N, M] the slot uses for the antenna entries ``ant``
        (`SlotPhysics.antenna_positions`). A reading without entries (fixed arrays, candidate
        layouts) takes a layout that depends on the slot alone, so it is computed once a slot
        (the observation, the heuristic and the step share it)."""
        if self.layout.antennas.per_uav:
            return self.physics.antenna_positions(self.state, ant)
        if self._layout is None:
            # no gradient reaches a layout chosen from the slot alone: the choice runs in
            # inference mode (a fifth less torch overhead at small batches), and its results
            # leave it as ordinary tensors (clones), which later autograd may read
            with torch.inference_mode():
                r, sinr = self.physics.choose_layout(self.state, ant)
            self._layout = r.clone()
            self._layout_sinr = None if sinr is None else sinr.clone()
        return self._layout.clone()

    def observation(self) -> np.ndarray:
        """The state (18), scaled to order one: [B, obs_size] float32 (table in MAISACEnv)."""
        sinr = None
        if self.cfg.observation_features == "sinr":
            heur = self.heuristic_action()
            r = self.slot_layout(self.layout.split(heur.to(self.dtype)).antennas)
            sinr = self._layout_sinr  # the layout score's, where it chose the layout
            if sinr is None:
                sinr = equal_power_sinr_db(self.physics, self.state, heur, r)
        return observe(self.physics, self.state, sinr)

    # ------------------------------------------------------------------ one slot
    def _slot(self, action: Tensor) -> tuple[ActionParts, Tensor, SlotOutcome, Tensor, Tensor]:
        """The slot's outcome for ``action`` [B, size]: (its parts, antenna positions r,
        `SlotPhysics.evaluate`'s outcome, se, sensing penalty), without gradients."""
        with torch.no_grad():
            parts = self.layout.split(action.to(self.device, self.dtype))
            r = self.slot_layout(parts.antennas)
        # the outcome is read as numbers only (reward, info): computed in inference mode
        with torch.inference_mode():
            out = self.physics.evaluate(self.state, r, parts.beams, parts.logits)
            se, sense_pen = self.physics.objective(out.user_sinr, out.sensing_sinr)
        return parts, r, out, se, sense_pen

    def _fly(self, vel: Tensor) -> Tensor:
        """The UAV positions after the slot (17e-17i): the flight reading's velocity command
        plus guidance through `flight.fly`, or the fixed circle."""
        cfg = self.cfg
        if cfg.fixed_trajectory:
            return circle(cfg, self.t + 1, self.B, self.dtype, self.device)
        return fly(
            self.state.uav_pos,
            self.layout.flight.command(vel, self.heuristic_velocity, self.ascent_velocity),
            self.state.assoc.guidance,
            v_max=cfg.v_max_m,
            guidance_gain=cfg.guidance_gain if cfg.guided else 0.0,
            area=cfg.area_m,
            z_min=cfg.z_min_m,
            z_max=cfg.z_max_m,
        )

    def ascent_velocity(self) -> Tensor:
        """u* [B, N, 3] in [-1, 1] of ``flight_action='ascent'`` (beyond the paper; model.md
        §10): the velocity added to the heuristic's command that `flight_ascent_steps` Adam steps
        (learning rate `flight_ascent_lr`, on atanh u from 0) find best on the flight's one-step
        model, `SlotPhysics.flight_reward` at the sensing step's 1 dB stand-in: the next slot's
        se - sensing penalty at the heuristic's slot decisions, the next slot seen as the current
        one shows it (an imagined copy without the draws, `imagine`, whose association is the
        one at the heuristic's next positions, held; the arrays hold the current slot's layout).
        The ascent runs from `flight_ascent_starts` starting commands at once (`ascent_starts`;
        with 0 steps they are only scored), and the best iterate of all is kept (u = 0, the
        heuristic's flight, among them). With `flight_ascent_rounds` R > 1 the search runs R
        times, each later round from `refined_starts` around the best so far."""
        cfg, state = self.cfg, self.state
        h = self.heuristic_velocity()
        g = cfg.guidance_gain if cfg.guided else 0.0
        offset = cfg.v_max_m * (g * state.assoc.guidance + h)
        with torch.no_grad():
            img = self.imagine(1, knows_draws=False)
            heur = fly(
                state.uav_pos,
                h,
                state.assoc.guidance,
                v_max=cfg.v_max_m,
                guidance_gain=g,
                area=cfg.area_m,
                z_min=cfg.z_min_m,
                z_max=cfg.z_max_m,
            )
            img.advance(heur, state.r)
            nxt = img.state.geometry(
                r=self.slot_layout(
                    self.layout.split(
                        torch.zeros(self.B, self.layout.size, dtype=self.dtype, device=h.device)
                    ).antennas
                )
            )
        here = state.geometry()
        S, B, steps = cfg.flight_ascent_starts, self.B, cfg.flight_ascent_steps
        if S > 1:
            here, nxt, offset = here.tile(S), nxt.tile(S), offset.repeat(S, 1, 1)
        best = torch.zeros_like(h)
        best_val = torch.full((B,), -torch.inf, dtype=h.dtype, device=h.device)
        rows = torch.arange(B, device=h.device)
        for rnd in range(cfg.flight_ascent_rounds):
            if rnd == 0:
                z = self.ascent_starts(S, offset[:B] / cfg.v_max_m, h.dtype)
            else:  # the design again, around the best so far, its radius halved each round
                z = self.refined_starts(S, best, 0.9 / 2**rnd)
            z = z.flatten(0, 1).requires_grad_(steps > 0)
            opt = torch.optim.Adam([z], lr=cfg.flight_ascent_lr) if steps > 0 else None
            for i in range(steps + 1):
                # the last pass only scores: in inference mode (less torch overhead)
                with torch.enable_grad() if i < steps else torch.inference_mode():
                    u = torch.tanh(z)
                    val = self.physics.flight_reward(
                        here, nxt, offset, u, 1.0, scale=1.0, next_value=self.flight_value
                    )
                v, j = val.detach().view(S, B).max(0)
                better = v > best_val
                best_val = torch.where(better, v, best_val)
                pick = u.detach().view(S, B, *h.shape[1:])[j, rows]
                best = torch.where(better.view(-1, 1, 1), pick, best)
                if i == steps:
                    break
                opt.zero_grad()
                (-val.sum()).backward()
                opt.step()
        return best.clone()  # an ordinary tensor, whatever mode scored it

    def _design(self, count: int) -> Tensor:
        """[count, 3N] float64 in [-1, 1]: the first ``count`` points of the scrambled Sobol
        sequence (seed 0) of the ascent's starts, the same every call (drawn once)."""
        if count not in self._designs:
            sobol = torch.quasirandom.SobolEngine(3 * self.cfg.n_uav, scramble=True, seed=0)
            design = 2 * sobol.draw(count, dtype=torch.float64) - 1
            self._designs[count] = design.to(self.device)
        return self._designs[count]

    def refined_starts(self, starts: int, best: Tensor, radius: float) -> Tensor:
        """[starts, B, N, 3] pre-tanh commands of a later round of `ascent_velocity`
        (`flight_ascent_rounds`): the best command so far ``best`` [B, N, 3] first, then the
        scrambled Sobol design of `ascent_starts` scaled to ``radius`` around it."""
        n = self.cfg.n_uav
        lim = 0.999
        z = torch.atanh(best.clamp(-lim, lim)).unsqueeze(0).repeat(starts, 1, 1, 1)
        if starts > 1:
            d = radius * self._design(starts - 1)
            u = (best.unsqueeze(0) + d.view(starts - 1, 1, n, 3).to(best.dtype)).clamp(-lim, lim)
            z[1:] = torch.atanh(u)
        return z

    def ascent_starts(self, starts: int, offset: Tensor, dtype: torch.dtype) -> Tensor:
        """[starts, B, N, 3] pre-tanh starting commands of `ascent_velocity`
        (`flight_ascent_starts`), relative to the heuristic's ``offset`` [B, N, 3] (units of
        V): 0 (the heuristic's command) first; then the displacement the copy flew last slot
        (0 before its first); then a scrambled Sobol design (seed 0, the same every slot) over
        [-0.9, 0.9]^(3N), centred on that last displacement."""
        n, B = self.cfg.n_uav, offset.shape[0]
        z = torch.zeros(starts, B, n, 3, dtype=dtype, device=offset.device)
        if starts == 1:
            return z
        last = self._last_flown if self._last_flown is not None else offset
        centre = last - offset
        z[1] = torch.atanh(centre.clamp(-0.9, 0.9))
        if starts > 2:
            d = 0.9 * self._design(starts - 2)
            u = (centre.unsqueeze(0) + d.view(starts - 2, 1, n, 3).to(dtype)).clamp(-0.9, 0.9)
            z[2:] = torch.atanh(u)
        return z

    def collisions(self, new: Tensor) -> Tensor:
        """[B] long: the UAV pairs closer than D_0 at the positions ``new`` [B, N, 3] (17h;
        each costs f_col in reward (20))."""
        n = self.cfg.n_uav
        d_uav = distance(new, new)
        iu = torch.triu_indices(n, n, 1, device=new.device)
        return (d_uav[:, iu[0], iu[1]] < self.cfg.d0_m).sum(-1)

    def check_flight(self, new: Tensor) -> Tensor:
        """``new`` [B, N, 3], positions to fly to from the current ones, as the physics dtype;
        a ValueError naming ``uav_next`` where they leave the flight box (17e-17g) or lie more
        than V from the current positions (17i)."""
        cfg, pos = self.cfg, self.state.uav_pos
        new = torch.as_tensor(new, dtype=self.dtype, device=self.device)
        if new.shape != pos.shape:
            raise ValueError(
                f"uav_next: must have shape {tuple(pos.shape)}, got {tuple(new.shape)}"
            )
        if not bool(torch.isfinite(new).all()):
            raise ValueError("uav_next: must be finite")
        tol = 1e-9 * max(cfg.area_m, cfg.z_max_m, 1.0)
        box = {"dtype": self.dtype, "device": self.device}
        lo = torch.tensor([0.0, 0.0, cfg.z_min_m], **box) - tol
        hi = torch.tensor([cfg.area_m, cfg.area_m, cfg.z_max_m], **box) + tol
        if bool(((new < lo) | (new > hi)).any()):
            raise ValueError("uav_next: leaves the flight box [0, A]^2 x [z_min, z_max] (17e-17g)")
        step = torch.linalg.vector_norm(new - pos, dim=-1)
        if bool((step > cfg.v_max_m * (1 + 1e-9) + tol).any()):
            raise ValueError(
                f"uav_next: a UAV moves {float(step.max()):.6g} m, more than V = {cfg.v_max_m} m "
                "in one slot (17i)"
            )
        return new

    def advance(self, new: Tensor, r: Tensor) -> bool:
        """Leave the current slot with the UAVs at ``new`` and the arrays at ``r``: ground motion
        (and the draw's new ground velocities every T_resample slots), then the next slot's
        association (`enter_slot`). Returns whether the episode is over (after its last slot
        the state is the final observation's: attitude T was drawn for it)."""
        cfg, state = self.cfg, self.state
        self.t += 1
        targets, users, ground_vel = move_ground(cfg, state)
        if self.t % cfg.user_resample_slots == 0 and self.t < cfg.episode_slots:
            ground_vel = ground_velocity(cfg, self.draw, self.t)
        self.enter_slot(new, users, targets, ground_vel, r)
        return self.t >= cfg.episode_slots

    def step(
        self, action: Tensor, uav_next: Tensor | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Apply one action [B, size] (already validated and clipped): reward (20) of this slot,
        then flight, ground motion and the next slot's association. Returns obs, reward,
        truncated, info (arrays with a leading B axis).

        ``uav_next`` [B, N, 3], where given, is where the UAVs fly instead of the flight
        reading's map of the action's velocity (which is then unused): any flight that keeps
        (17e-17g) and (17i), checked by `check_flight` (a planner's, `maisac.planner`)."""
        if not self._ready:
            raise RuntimeError("reset() must be called before step()")
        cfg, state = self.cfg, self.state
        parts, r, out, se, sense_pen = self._slot(action)
        new = self._fly(parts.velocity) if uav_next is None else self.check_flight(uav_next)
        self._last_flown = (new - state.uav_pos) / cfg.v_max_m
        collisions = self.collisions(new)
        reward = se - sense_pen - cfg.f_col * collisions
        model = self.physics.slot_model(state, out, r)
        offset = None
        if cfg.flight_model_weight > 0:  # the flight map's offset at this slot
            g = cfg.guidance_gain if cfg.guided else 0.0
            off = self.layout.flight.offset(
                self.heuristic_velocity, self.B, self.dtype, self.device
            )
            offset = cfg.v_max_m * (g * state.assoc.guidance + off)
        info = {
            "sum_rate_mbps": _np(out.user_rate.sum(-1) / 1e6),
            "spectral_efficiency": _np(se),
            "user_sinr": _np(out.user_sinr),
            "sensing_sinr": _np(out.sensing_sinr),
            "sensing_ok": _np(out.sensing_sinr >= cfg.gamma_thr),
            "sensing_penalty": _np(sense_pen),
            "collisions": _np(collisions),
            "serving_user": _np(state.assoc.serving_user),
            "serving_target": _np(state.assoc.serving_target),
            "receiver": _np(out.receiver),
            "power_per_uav": _np(out.power.sum(-1)),
            "antenna_positions": _np(r),
            "slot": np.full(self.B, self.t),
        }
        truncated = self.advance(new, r)
        self._ready = not truncated
        obs = self.observation()
        if offset is not None:  # the flight's one-step model: the next slot as it came
            heur = self.heuristic_action()
            r_next = self.slot_layout(self.layout.split(heur.to(self.dtype)).antennas)
            live = torch.full(
                (self.B, 1), 0.0 if truncated else 1.0, dtype=torch.float64, device=self.device
            )
            nxt = self.state.geometry(r=r_next).flat()
            model = torch.cat([model, nxt, offset.reshape(self.B, -1).double(), live], dim=-1)
        info["slot_model"] = _np(model.double())
        return obs, _np(reward), np.full(self.B, truncated), info

    # ------------------------------------------------------------------ the heuristic
    def heuristic_action(self) -> Tensor:
        """The heuristic policy's action [B, size] in [-1, 1]: each reading's own (`maisac.
        readings`): the beam reading's beams (maximum ratio at the layout the antenna reading
        then takes, where the action holds beams; none under 'wmmse' and 'slnr', whose beams are
        then the heuristic's), equal power (zero logits), the antenna reading's own layout (the
        fixed array; the best candidate under 'candidates'), and the flight of
        `heuristic_velocity`. At the defaults it is the zero action."""
        lay, B = self.layout, self.B
        ant = lay.antennas.heuristic(self.fa_r, B)
        beams = lay.beams.heuristic(
            lambda: self.physics.mr_slot_beams(self.state, self.slot_layout(ant.clamp(-1, 1)))
        )
        logits = lay.power.zero(B, self.dtype, self.device)
        vel = lay.flight.heuristic(self.heuristic_velocity, B, self.dtype, self.device)
        return lay.join(vel, ant.clamp(-1, 1), beams, logits).clamp(-1, 1)

    def heuristic_velocity(self) -> Tensor:
        """The heuristic's velocity command [B, N, 3] in [-1, 1]: along the clustering guidance
        F_n (without clustering, toward the mean of the UAV's served users through the same
        force law, `guidance_forces`) while descending (z command -1). The flight map adds
        g F_n to it and clips the displacement to V (17i)."""
        cfg, state = self.cfg, self.state
        if cfg.uses_clustering:
            F = state.assoc.guidance
        else:
            alpha_u = state.assoc.alpha_users
            cnt = alpha_u.sum(-1, keepdim=True)
            mean = (alpha_u.unsqueeze(-1) * state.user_pos.unsqueeze(-3)).sum(-2)
            mean = mean / cnt.clamp_min(1)
            mean = torch.where(cnt > 0, mean, torch.full_like(mean, torch.nan))
            F = guidance_forces(state.uav_pos, mean, cfg)
        vel = F.clone()
        vel[..., 2] = -1.0
        return vel.clamp(-1, 1)


# ---------------------------------------------------------------------------------------------
# Gymnasium front ends
# ---------------------------------------------------------------------------------------------
def _np(x: Tensor) -> np.ndarray:
    """A tensor's values as a numpy array (copied to the CPU from another device)."""
    return x.detach().cpu().numpy()


def _check_action(action, size: int, B: int | None, device: torch.device) -> Tensor:
    """Shape, NaN and inf checks; finite values outside [-1, 1] are clipped; on ``device``."""
    a = np.asarray(action.detach().cpu() if isinstance(action, Tensor) else action)
    if not np.issubdtype(a.dtype, np.number):
        raise ValueError(f"action: must be numeric, got dtype {a.dtype}")
    want = (size,) if B is None else (B, size)
    if a.shape != want:
        raise ValueError(f"action: expected shape {want}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError("action: contains NaN or infinite values")
    a = np.clip(a.astype(np.float64), -1.0, 1.0)
    return torch.as_tensor(a if B is not None else a[None], device=device)


def _config(config: ScenarioConfig | dict | None, overrides: dict) -> ScenarioConfig:
    if config is None:
        config = ScenarioConfig()
    elif isinstance(config, dict):
        config = ScenarioConfig.from_dict(config)
    elif not isinstance(config, ScenarioConfig):
        raise ValueError(f"config: expected ScenarioConfig, dict or None, got {type(config)}")
    return config.replace(**overrides) if overrides else config


class _CoreFront:
    """What both environments expose of their `ScenarioCore` (besides the Gymnasium API)."""

    config: ScenarioConfig
    core: ScenarioCore

    @property
    def dtype(self) -> torch.dtype:
        """The torch dtype of the physics (float64 or float32)."""
        return self.core.dtype

    @property
    def device(self) -> torch.device:
        """The torch device of the physics' tensors."""
        return self.core.device

    @property
    def slot_model_size(self) -> int:
        """S, the entries of ``info['slot_model']`` per copy (`SlotPhysics.slot_model_size`)."""
        return self.core.physics.slot_model_size

    def slot_model_reward(self, model, action, step_db: float = 0.0) -> Tensor:
        """The reward (se - sensing penalty) of the slot whose info held ``model`` [..., S] under
        ``action`` [..., A] (every entry but the velocity enters; `slot_entries`): tensors or
        arrays (an array is read onto the physics' `device`, a tensor stays where it is), [...],
        differentiable in a tensor ``action``; ``step_db`` > 0 adds the gradient
        of a logistic stand-in for the sensing step at Gamma_thr (`SlotPhysics.slot_model_reward`,
        `SlotPhysics.sensing_step_surrogate`)."""
        step_db = float(step_db)
        if not (np.isfinite(step_db) and step_db >= 0):
            raise ValueError(f"step_db: must be a finite number >= 0, got {step_db}")
        dev = self.core.device
        model = model if isinstance(model, Tensor) else torch.as_tensor(model, device=dev)
        action = action if isinstance(action, Tensor) else torch.as_tensor(action, device=dev)
        S = self.slot_model_size
        if model.shape[-1:] != (S,):
            raise ValueError(
                f"model: needs {S} reals a slot (this version's info['slot_model']), got shape "
                f"{tuple(model.shape)}"
            )
        return self.core.physics.slot_model_reward(model, action, step_db)

    def slot_entries(self) -> Tensor:
        """[A] bool: the action entries on which a learner's policy loss follows
        `slot_model_reward` in place of the critics' gradient: all but the velocity
        (`ActionLayout.slot_entries`), and the velocity too where the flight's one-step model
        replaces the critics there (``flight_model_weight`` > 0, ``flight_model_mode``
        'replace'). On the CPU."""
        cfg = self.config
        if cfg.flight_model_weight > 0 and cfg.flight_model_mode == "replace":
            return torch.ones(self.core.layout.size, dtype=torch.bool, device="cpu")
        return self.core.layout.slot_entries()

    def power_entries(self) -> Tensor:
        """[A] bool: the power-logit entries (`ActionLayout.logit_entries`)."""
        return self.core.layout.logit_entries()


class MAISACEnv(_CoreFront, gym.Env):
    """Multi-UAV movable-antenna ISAC: one centralised agent (paper Section III-B, model.md §7).

    ## Description

    N UAVs with linear arrays (movable or fixed, by scheme) serve K_c moving ground users and
    sense K_s moving targets bistatically. Each slot the agent sets what the config's action
    readings leave to it (`maisac.readings`): at the defaults, a correction of each UAV's computed
    flight command (the heuristic's plus the ascent's u*) and the power split; the paper's literal
    action also sets the antenna positions and one beam and power logit per service slot.
    Association comes from HDBSCAN (Algorithm 1) or the nearest UAV, by scheme (model.md §8).

    ## Action Space (eq. 19)

    ``Box(-1, 1, (A,), float32)``, laid out by `ActionLayout`. At the defaults (N = 3 UAVs,
    K_s = 3 targets, K_c = 9 users; readings 'wmmse', 'entity', 'candidates', 'ascent')
    A = 21:

    | index | part | meaning |
    |---|---|---|
    | 3n .. 3n+2 (n < N) | UAV n's velocity correction a | v = h + u* + s a, s = 0.1 (below) |
    | 9 .. 11 | the targets' power logits | split of the serving UAV's P_max |
    | 12 .. 20 | the users' power logits | the users' weights in the WMMSE precoder |

    The flight map moves UAV n by clip_norm(V (g F_n + v), V), then clips to the flight box
    (17e-17i; `flight.fly`); h is the heuristic's command (`ScenarioCore.heuristic_velocity`),
    u* the ascent's (`ScenarioCore.ascent_velocity`; 0 under 'residual') and s is
    ``flight_residual_scale``. Each UAV's P_max is split by a softmax of the logits of
    the entities it serves (`channel.split_power`); under 'wmmse' the targets keep their part
    and the users' part is shared out by the weighted-MMSE precoder, each user weighted by its
    share (`readings.WmmseBeams`). Each reading changes its part (per UAV:
    velocity, antennas, then xi service slots, slot i serving the UAV's i-th entity, targets
    first; `maisac.readings`):

    | reading (default first) | entries | decoded into |
    |---|---|---|
    | ``flight_action``: 'ascent' | 3 per UAV | v = h + u* + s a |
    | 'residual' | 3 per UAV | v = h + s a |
    | 'absolute' (the paper's) | 3 per UAV | v = a |
    | ``antenna_action``: 'candidates' | 0 | the best of 16 uniform layouts, each slot |
    | 'fixed' | 0 | the lambda/2 layout |
    | 'aperture' | 1 per UAV | a uniform array's spacing (`aperture_positions`) |
    | 'positions' (the paper's) | M per UAV | each antenna's place (`ma_positions`, 17c-d) |
    | ``beam_action``: 'wmmse' | 0 | WMMSE user beams and power, clutter-aware target beams |
    | 'slnr' | 0 | SLNR user and clutter-aware target beams |
    | 'absolute' (the paper's) | 2M per slot | Re then Im of the slot's beam, normalised |
    | ``power_action``: 'entity' | K_s + K_c at the end | one logit per entity |
    | 'slot' (the paper's) | 1 per slot | the logit of the slot's entity |

    FA schemes ignore the antenna entries, fixed-trajectory schemes the velocity. The paper's
    literal action (absolute flight, positions, absolute beams, slot logits) has 183 entries.
    A wrong shape, NaN or inf raises ``ValueError``; finite values outside [-1, 1] are
    clipped.

    ## Observation Space (eq. 18)

    ``Box(-1, 1, (obs_size,), float32)``; parts in this order (`observation_parts`; defaults give
    397 entries, 385 with ``observation_features='none'``):

    | part | shape | scaling |
    |---|---|---|
    | Re, Im of user channels h (7) | 2 x N x K_c x M | times z_min / sqrt(beta_0): abs <= 1 |
    | Re, Im of steering vectors a_{n,ks} (6) | 2 x N x K_s x M | none: unit modulus |
    | UAV positions | N x 3 | x / area, y / area, z / z_max |
    | user positions (x, y) | K_c x 2 | / area |
    | target positions (x, y) | K_s x 2 | / area |
    | current antenna positions r | N x M | / D_off |
    | association alpha (targets then users) | N x (K_s + K_c) | one-hot columns |
    | guidance F_n | N x 3 | F / (1 + abs(F)) |
    | compensated array axis (x, y) | N x 2 | unit (not in the paper; shows eq. 5's effect) |
    | slot t / T | 1 | in [0, 1] (not in the paper; makes truncation observable) |
    | equal-power SINRs (targets, users) | K_s + K_c | dB / 20 (with ``'sinr'`` features) |

    The last part (the default ``observation_features='sinr'``; not in the paper) holds the
    targets' Gamma / Gamma_thr and the users' gamma under the heuristic's beams and an equal
    power split (`maisac.observation.equal_power_sinr_db`).

    ## Rewards (eq. 20)

    r = sum_k log2(1 + gamma_k) - f_1 sum_{ks: Gamma_ks < Gamma_thr} min(Gamma_thr / Gamma_ks,
    cap) - f_col (UAV pairs closer than D_0 after the flight), with f_1 = 1, cap = 10,
    f_col = 5 by default. The rate enters in bit/s/Hz (model.md §7 Reading).

    ## Starting State

    UAVs uniform in the flight box at least D_0 apart (or on the circle of schemes 3-4), users
    in Gaussian hotspots (or uniform), targets uniform, antennas at the fixed half-wavelength
    layout, association of slot 0.

    ## Episode Truncation

    After T = ``episode_slots`` slots (``truncated=True``); never terminated.

    ## Info

    ``sum_rate_mbps``, ``spectral_efficiency``, ``user_sinr`` (K_c), ``sensing_sinr`` (K_s),
    ``sensing_ok`` (K_s), ``sensing_penalty``, ``collisions``, ``serving_user``,
    ``serving_target``, ``receiver``, ``power_per_uav`` (N), ``antenna_positions`` (N x M),
    ``slot``, and ``slot_model`` (`slot_model_size` float64 reals: the slot's geometry,
    `maisac.scenario.SlotGeometry`, from which `slot_model_reward` gives the slot's reward under
    any other beams, power logits and antenna entries).

    ## Arguments

    ``config``: a `ScenarioConfig` (or dict, or None for the defaults); keyword overrides of
    its fields; ``dtype``: torch.float64 (default) or torch.float32 for the physics;
    ``device``: the torch device of its tensors (default ``"cpu"``; observations, rewards and
    infos are numpy arrays on every device); ``render_mode``: None (rendering is
    `maisac.record`'s).
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        config: ScenarioConfig | dict | None = None,
        *,
        dtype: torch.dtype = torch.float64,
        device: torch.device | str = "cpu",
        render_mode: str | None = None,
        **overrides: Any,
    ):
        self.config = _config(config, overrides)
        if render_mode is not None:
            raise ValueError(
                f"render_mode: none supported (use maisac.record), got {render_mode!r}"
            )
        self.render_mode = None
        self.core = ScenarioCore(self.config, 1, dtype, device)
        self.observation_space = spaces.Box(
            -1.0, 1.0, shape=(self.core.obs_size,), dtype=np.float32
        )
        self.action_space = spaces.Box(-1.0, 1.0, shape=(self.core.layout.size,), dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.core.reset([self.np_random])
        return self.core.observation()[0], {}

    def step(self, action, uav_next=None):
        """Gymnasium's step; ``uav_next`` [N, 3] (optional, beyond the API) flies the UAVs there
        instead of the action's velocity (`ScenarioCore.step`; a planner's flight)."""
        a = _check_action(action, self.core.layout.size, None, self.core.device)
        if uav_next is not None:
            uav_next = torch.as_tensor(uav_next, dtype=self.core.dtype, device=self.core.device)
            if uav_next.shape != (self.config.n_uav, 3):
                raise ValueError(
                    f"uav_next: must have shape ({self.config.n_uav}, 3), got "
                    f"{tuple(uav_next.shape)}"
                )
            uav_next = uav_next.unsqueeze(0)
        obs, reward, truncated, info = self.core.step(a, uav_next=uav_next)
        info = {k: v[0] for k, v in info.items()}
        return obs[0], float(reward[0]), False, bool(truncated[0]), info

    def heuristic_action(self) -> np.ndarray:
        """The heuristic policy's action for the current state (`ScenarioCore.heuristic_action`)."""
        return _np(self.core.heuristic_action()[0]).astype(np.float32)


class MAISACVectorEnv(_CoreFront, VectorEnv):
    """B independent copies of `MAISACEnv`, stepped together with tensor operations.

    Follows Gymnasium's vector API with ``AutoresetMode.NEXT_STEP`` (as `SyncVectorEnv`): the
    step after a truncation resets every copy (they share T) and returns the first observation
    with reward 0. ``reset(seed=s)`` seeds copy b with ``s + b``, so copy b equals
    ``MAISACEnv(config).reset(seed=s + b)`` step for step. Info values are arrays with a leading
    B axis (and Gymnasium's ``_key`` masks); ``info['slot_model']`` is [B, S]. ``dtype`` and
    ``device`` as `MAISACEnv`'s.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(
        self,
        num_envs: int = 8,
        config: ScenarioConfig | dict | None = None,
        *,
        dtype: torch.dtype = torch.float64,
        device: torch.device | str = "cpu",
        **overrides: Any,
    ):
        self.config = _config(config, overrides)
        self.num_envs = num_envs
        self.core = ScenarioCore(self.config, num_envs, dtype, device)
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
        a = _check_action(actions, self.core.layout.size, self.num_envs, self.core.device)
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
        return _np(self.core.heuristic_action()).astype(np.float32)


def _register() -> None:
    if ENV_ID not in gym.registry:
        gym.register(
            id=ENV_ID,
            entry_point="maisac.env:MAISACEnv",
            vector_entry_point="maisac.env:MAISACVectorEnv",
            max_episode_steps=None,
        )


_register()
