"""The flight's upper reference: a receding-horizon planner for the UAVs' velocities (beyond the
paper; model.md §10, "The flight's upper reference").

Each slot, for every copy of a `maisac.env.ScenarioCore`, the cross-entropy method searches the
next H displacements of every UAV for the largest sum of reward (20) over the H slots they
lead to, on imagined copies of the slot (`ScenarioCore.imagine`): the copies see what the
current slot shows (later attitudes at zero, the clutter at its mean RCS, the ground entities at
their current velocities; with ``knows_draws`` they know the episode's future draws instead, an
oracle), hold the clustering within the horizon (the per-slot association follows the imagined
UAVs), and decide
each imagined slot as the heuristic does (equal power, the beam reading's beams) with a
cheaper antenna reading by default (the fixed array: a twentieth of the cost of the candidate
layouts). The first displacement of the best sequence is flown, and the rest seeds the next
slot's search.

A displacement is V u with u in the unit ball (the planner draws u in [-1, 1]^3 and the flight
map clips its norm), then clipped to the flight box (17e-17g, 17i) by `maisac.flight.fly`
without guidance: every flight the constraints allow. One candidate in each search flies the
heuristic's own command (the clustering guidance), so that the chosen sequence is never worse
than the heuristic's on the imagined slots.

`play_planned` plays whole episodes (batched, the same episodes as `maisac.evaluation.evaluate`
with the same seed) with the planner's flight and the heuristic's slot decisions.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import Tensor

from maisac.config import ANTENNA_ACTIONS, ScenarioConfig
from maisac.flight import fly
from maisac.metrics import EpochStats

__all__ = ["PlannerSettings", "FlightPlanner", "play_flight", "play_planned"]


@dataclass(frozen=True)
class PlannerSettings:
    """The cross-entropy search of `FlightPlanner` (validated)."""

    horizon: int = 5
    """H, the slots whose rewards a sequence of H displacements is scored by (the slots after
    the current one: the current slot's reward does not depend on its flight)."""
    population: int = 32
    """Candidate sequences a search iteration scores per copy (two of them fixed: the
    heuristic's flight, and the current mean)."""
    iterations: int = 3
    """Search iterations per slot."""
    knots: int = 2
    """K: the search noise is drawn for K blocks of the horizon and held over each block's slots
    (at most H; H gives every slot its own), so that a long horizon is searched in K N 3
    dimensions instead of H N 3."""
    elites: int = 6
    """The best candidates the next iteration's mean and spread are fitted to."""
    init_std: float = 0.5
    """The spread of the first iteration's commands around the warm start (per axis, in units
    of V)."""
    min_std: float = 0.05
    """The smallest spread a refit may take."""
    imagined_antennas: str | None = "fixed"
    """The antenna reading of the imagined slots (`ScenarioConfig.antenna_action`); None: the
    scenario's own. The flown slots always use the scenario's."""
    knows_draws: bool = False
    """Whether the imagined slots know the episode's future draws (attitudes, clutter RCS,
    the ground entities' redrawn velocities: an oracle no policy has) or only what the current
    slot shows (zero attitude, the mean RCS, the current ground velocities kept; the default).
    `ScenarioCore.imagine`."""
    seed: int = 0
    """With each episode's seed, seeds the copy's own search noise (so an episode plans the
    same alone or in a batch)."""

    def __post_init__(self) -> None:
        for name in ("horizon", "population", "iterations", "knots", "elites"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ValueError(f"{name}: must be an integer >= 1, got {v!r}")
        if self.population < 3:
            raise ValueError(
                f"population: must be >= 3 (two fixed candidates), got {self.population}"
            )
        if self.elites > self.population:
            raise ValueError(
                f"elites: must be at most population ({self.population}), got {self.elites}"
            )
        for name in ("init_std", "min_std"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v >= 0):
                raise ValueError(f"{name}: must be a finite number >= 0, got {v!r}")
        if self.min_std > self.init_std:
            raise ValueError(
                f"min_std: must be at most init_std ({self.init_std}), got {self.min_std}"
            )
        if not isinstance(self.knows_draws, bool):
            raise ValueError(f"knows_draws: must be True or False, got {self.knows_draws!r}")
        if self.imagined_antennas is not None and self.imagined_antennas not in ANTENNA_ACTIONS:
            raise ValueError(
                f"imagined_antennas: must be None or one of {ANTENNA_ACTIONS}, got "
                f"{self.imagined_antennas!r}"
            )


def _displace(cfg: ScenarioConfig, pos: Tensor, u: Tensor) -> Tensor:
    """The positions after displacements V u [..., N, 3] from ``pos``: `maisac.flight.fly`
    without guidance (the norm clipped to V, then the flight box)."""
    return fly(
        pos,
        u,
        torch.zeros_like(u),
        v_max=cfg.v_max_m,
        guidance_gain=0.0,
        area=cfg.area_m,
        z_min=cfg.z_min_m,
        z_max=cfg.z_max_m,
    )


class FlightPlanner:
    """Receding-horizon cross-entropy planning of the UAVs' displacements (module docstring).

    ``reset(core, seeds)`` at the start of the episodes (one seed per copy), then ``plan(core)``
    each slot gives the positions [B, N, 3] to fly to (for `ScenarioCore.step`'s ``uav_next``).
    ``last_value`` holds the imagined return of the flown sequence per copy.
    """

    def __init__(self, settings: PlannerSettings | None = None):
        self.settings = settings or PlannerSettings()
        self._prev: Tensor | None = None  # [B, H, N, 3] the last chosen sequence (units of V)
        self._gens: list[torch.Generator] = []
        self.last_value: Tensor | None = None

    def reset(self, core: Any, seeds: list[int]) -> None:
        """Forget the warm start; seed each copy's search noise from (settings.seed, its seed)."""
        if core.cfg.fixed_trajectory:
            raise ValueError(
                f"core: scheme {core.cfg.scheme!r} flies the fixed circle; there is no flight "
                "to plan"
            )
        if len(seeds) != core.B:
            raise ValueError(f"seeds: need one per copy ({core.B}), got {len(seeds)}")
        self._prev = None
        self._gens = []
        for s in seeds:
            ss = np.random.SeedSequence([int(self.settings.seed), int(s)])
            self._gens.append(torch.Generator().manual_seed(int(ss.generate_state(1)[0])))

    def imagined_config(self, cfg: ScenarioConfig) -> ScenarioConfig:
        """The config the imagined slots are scored under."""
        ant = self.settings.imagined_antennas
        return cfg if ant is None else dataclasses.replace(cfg, antenna_action=ant)

    # ------------------------------------------------------------------ scoring
    def imagined_returns(
        self, core: Any, commands: Tensor, heuristic_rows: Tensor | None = None
    ) -> tuple[Tensor, Tensor]:
        """Score ``commands`` [B, P, H, N, 3] (units of V) from the core's current slot.

        Rows where ``heuristic_rows`` [P] is True fly the heuristic's own command instead. The
        value of a row is the sum of reward (20) over the slots t+1 .. t+H that exist (the
        heuristic's slot decisions under `imagined_config`), less f_col for every collision the
        H displacements cause. Returns (values [B, P], the displacements flown [B, P, H, N, 3]
        in units of V, which replay the same flight through `maisac.flight.fly`)."""
        cfg = core.cfg
        B, P, H = commands.shape[:3]
        img = core.imagine(P, self.imagined_config(cfg), knows_draws=self.settings.knows_draws)
        dtype = core.dtype
        u = commands.to(core.device, dtype).reshape(B * P, H, cfg.n_uav, 3)
        heur = None
        if heuristic_rows is not None:
            heur = heuristic_rows.to(core.device).repeat(B).reshape(B * P, 1, 1)
        value = torch.zeros(B * P, dtype=dtype, device=core.device)
        flown = torch.zeros_like(u)
        done = False
        for h in range(min(H, cfg.episode_slots - core.t)):
            action = img.heuristic_action()
            if h > 0:  # slot t + h; slot t's reward is the same for every candidate
                _, _, _, se, pen = img._slot(action)
                value += se - pen
            pos = img.state.uav_pos
            new = _displace(cfg, pos, u[:, h])
            if heur is not None:
                new = torch.where(heur, img._fly(img.layout.split(action).velocity), new)
            value -= cfg.f_col * img.collisions(new)
            flown[:, h] = (new - pos) / cfg.v_max_m
            done = img.advance(new, img.state.r)
            if done:
                break
        if not done:
            _, _, _, se, pen = img._slot(img.heuristic_action())
            value += se - pen
        return value.reshape(B, P), flown.reshape(B, P, H, cfg.n_uav, 3)

    # ------------------------------------------------------------------ search
    def plan(self, core: Any) -> Tensor:
        """The positions [B, N, 3] to fly to from the core's current slot (within the flight
        box, at most V from the current positions)."""
        s = self.settings
        if len(self._gens) != core.B:
            raise RuntimeError("reset(core, seeds) must be called before plan()")
        cfg, dtype, dev = core.cfg, core.dtype, core.device
        B, P, H, N = core.B, s.population, s.horizon, cfg.n_uav
        if self._prev is None:
            mean = torch.zeros(B, H, N, 3, dtype=dtype, device=dev)
        else:  # shifted by one slot, the last displacement repeated
            mean = torch.cat([self._prev[:, 1:], self._prev[:, -1:]], dim=1)
        std = torch.full_like(mean, float(s.init_std))
        K = min(s.knots, H)
        block = torch.arange(H, device=dev) * K // H  # the knot of each slot of the horizon
        heur_rows = torch.zeros(P, dtype=torch.bool, device=dev)
        heur_rows[0] = True
        best_val = torch.full((B,), -torch.inf, dtype=dtype, device=dev)
        rows = torch.arange(B, device=dev)
        best = mean.clone()
        for _ in range(s.iterations):
            noise = torch.stack(  # drawn on the CPU, so the same on every device
                [
                    torch.randn((P, K, N, 3), generator=g, dtype=torch.float64, device="cpu")
                    for g in self._gens
                ]
            ).to(dev, dtype)[:, :, block]
            cand = (mean.unsqueeze(1) + std.unsqueeze(1) * noise).clamp(-1, 1)
            cand[:, 1] = mean.clamp(-1, 1)
            val, flown = self.imagined_returns(core, cand, heur_rows)
            top = val.argmax(-1)
            better = val[rows, top] > best_val
            best_val = torch.where(better, val[rows, top], best_val)
            best = torch.where(better.view(B, 1, 1, 1), flown[rows, top], best)
            idx = val.topk(s.elites, dim=-1).indices
            elite = torch.take_along_dim(flown, idx.view(B, -1, 1, 1, 1), dim=1)
            mean = elite.mean(1)
            std = elite.std(1, correction=0).clamp_min(float(s.min_std)) if s.elites > 1 else std
        self._prev = best
        self.last_value = best_val
        return _displace(cfg, core.state.uav_pos, best[:, 0])


def play_flight(
    config: ScenarioConfig,
    flight: Callable[[Any], Tensor],
    episodes: int = 10,
    seed: int = 10_000,
    dtype: torch.dtype = torch.float64,
    progress: Callable[[int, int], None] | None = None,
    on_slot: Callable[[Any, Tensor], None] | None = None,
    device: torch.device | str = "cpu",
) -> dict[str, Any]:
    """Play ``episodes`` whole episodes at once (episode i seeded ``seed + i``, as
    `maisac.evaluation.evaluate`) with the heuristic's slot decisions and the flight
    ``flight(core)``: the positions [B, N, 3] to fly to from the core's current slot (within
    the flight box and V; `ScenarioCore.step`'s ``uav_next``).

    ``on_slot(core, new)`` is called before each step (a recorder's hook); ``progress(slot, T)``
    after it; ``device``: the environments' torch device. Returns `evaluate`'s record
    (mean_return, std_return, returns, mean_sum_rate_mbps, sensing_ok_frac, sensing_all_ok_frac,
    steps) plus ``flight_s_per_slot`` (the seconds ``flight`` took for one slot of all the
    episodes)."""
    from maisac.env import MAISACVectorEnv
    from maisac.evaluation import _evaluation_record

    if not isinstance(episodes, int) or isinstance(episodes, bool) or episodes < 1:
        raise ValueError(f"episodes: must be an integer >= 1, got {episodes!r}")
    venv = MAISACVectorEnv(episodes, config, dtype=dtype, device=device)
    venv.reset(seed=seed)
    core = venv.core
    returns = np.zeros(episodes)
    total = EpochStats()
    flight_s = 0.0
    T = config.episode_slots
    for t in range(T):
        t0 = time.perf_counter()
        new = flight(core)
        flight_s += time.perf_counter() - t0
        if on_slot is not None:
            on_slot(core, new)
        _, reward, truncated, info = core.step(core.heuristic_action(), uav_next=new)
        returns += reward
        total.steps += episodes
        total.add_info(info, copies=episodes)
        if progress is not None:
            progress(t + 1, T)
        if truncated.all():
            break
    rec = _evaluation_record(returns.tolist(), total, seed)
    rec["flight_s_per_slot"] = flight_s / max(1, total.steps // episodes)
    return rec


def play_planned(
    config: ScenarioConfig,
    episodes: int = 10,
    seed: int = 10_000,
    settings: PlannerSettings | None = None,
    dtype: torch.dtype = torch.float64,
    progress: Callable[[int, int], None] | None = None,
    device: torch.device | str = "cpu",
) -> dict[str, Any]:
    """`play_flight` with the planner's flight: ``episodes`` whole episodes at once (episode i
    seeded ``seed + i``), the heuristic's slot decisions. Returns `play_flight`'s record with
    ``planner_s_per_slot`` (its ``flight_s_per_slot``) and the planner's ``settings``."""
    planner = FlightPlanner(settings)
    seeds = [seed + i for i in range(episodes)] if isinstance(episodes, int) else []

    def flight(core: Any) -> Tensor:
        if core.t == 0:
            planner.reset(core, seeds)
        return planner.plan(core)

    rec = play_flight(config, flight, episodes, seed, dtype, progress, device=device)
    rec["planner_s_per_slot"] = rec["flight_s_per_slot"]
    rec["settings"] = dataclasses.asdict(planner.settings)
    return rec
