"""CMA-ES over the weights of a policy network, a gradient-free baseline of the paper's Fig. 5.

The search space is the flattened weight vector x in R^n of a deterministic policy network
mu_x(s) = tanh(mlp(s)) (`maisac.nets.DeterministicActor`, default hidden [256, 256] as the other
learners). The `cma` package's `CMAEvolutionStrategy` samples a generation of lambda = ``popsize``
candidates x_i ~ m + sigma N(0, C); each candidate plays **one episode** (one epoch of
`maisac.train.train`'s loop, T slots from a fresh reset with that epoch's seed) and its fitness is
the episode's return R(x_i) = sum_t r_t (cma minimises, so it is told -R). After lambda epochs the
generation is told and m, sigma, C adapt. So one epoch = one episode played, for every learner:
the four learners share the x-axis of Fig. 5 (a generation is ``popsize`` epochs).

Covariance: separable CMA-ES (Ros and Hansen 2008), cma's ``CMA_diagonal=True``: C is diagonal,
linear time and memory in n. With maisac's 385 observations (the state (18) alone), 183
actions and [256, 256], n is about 2.1e5; a full C would hold 4.5e10 entries.
``diagonal=False`` runs full CMA-ES (small networks only).

Deterministic acting (`maisac.evaluation.agent_policy`) uses the distribution mean m, the
search's current estimate of the best weights (cma's ``xfavorite``); exploring uses the candidate
whose episode is being played, with no action noise (the exploration is in weight space).

Randomness: the candidates come from cma's option ``randn``, bound to this agent's own seeded
``numpy.random.Generator`` (cma's ``seed`` option would reseed the global numpy RNG instead); the
initial weights x0 = m_0 from the seeded torch initialisation; sigma_0 = ``sigma0``.

Checkpoints: `state_dict` holds the pickled `CMAEvolutionStrategy` as it was at the start of the
current generation (before ``ask``, generator included) and the returns told so far; loading
unpickles it and asks again, which reproduces the same candidates. The pickle drops three
attributes the algorithm never reads (``_tell2_args``, ``ary``, ``pop_sorted``: copies of a
generation, lambda n floats each) and the data logger: about 44 MB at maisac's n = 2.1e5. Loading a
checkpoint unpickles it: load only checkpoints you wrote.
"""

from __future__ import annotations

import copy
import functools
import pickle
from dataclasses import dataclass
from typing import Any

import cma
import numpy as np
import torch
from torch import Tensor

from maisac.agent import (
    HyperparameterDict,
    OnPolicyAgent,
    check_common_fields,
    seed_streams,
    seeded_init,
)
from maisac.buffers import Rollout
from maisac.config import check_rule
from maisac.nets import DeterministicActor

__all__ = ["CMAESConfig", "CMAES", "StandardNormal"]


@dataclass(frozen=True)
class CMAESConfig(HyperparameterDict):
    """CMA-ES hyperparameters. The paper gives only the common ones (hidden [256, 256], 1200
    epochs); the others are cma's defaults or stated here.

    The loop (`maisac.train.train`) reads ``epochs``; an epoch is one episode.
    """

    hidden: tuple[int, ...] = (256, 256)
    """Hidden layer widths of the policy network (paper's common setting: [256, 256])."""
    epochs: int = 1200
    """Episodes played in all (paper: 1200 epochs): epochs // popsize generations are told (30
    for maisac); the candidates of a last, incomplete generation are played but not told."""
    popsize: int | None = None
    """lambda, candidates per generation. None: cma's default 4 + floor(3 ln n) (40 for maisac's
    n of about 2.1e5, 27 for Pendulum at [256, 256])."""
    sigma0: float = 0.1
    """Initial step size sigma_0, in weight units (estool's CMA-ES default; cma adapts it)."""
    diagonal: bool = True
    """Separable CMA-ES (cma's CMA_diagonal=True: diagonal C, O(n) memory). False: full C, O(n^2)
    memory, for small networks only."""

    def __post_init__(self) -> None:
        check_common_fields(self)
        need = functools.partial(check_rule, self)  # need(ok, name, rule)
        need(self.popsize is None or self.popsize >= 2, "popsize", "must be None or >= 2")
        need(self.sigma0 > 0, "sigma0", "must be > 0")


class StandardNormal:
    """cma's ``randn`` option: ``randn(lam, n)`` -> [lam, n] standard normals from a seeded
    ``numpy.random.Generator`` (picklable, so the generator travels with the strategy)."""

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng

    def __call__(self, *shape: int) -> np.ndarray:
        return self.rng.standard_normal(shape)


def _pickle_strategy(es: cma.CMAEvolutionStrategy) -> bytes:
    """Pickle ``es`` without the copies of a generation it keeps for inspection only."""
    lean = copy.copy(es)  # shallow: only the dropped attributes differ from ``es``
    lean._tell2_args = None  # the arguments of the last tell (debugging record)
    lean.ary = None  # the last samples; ask() refills it, tell() never reads it
    lean.pop_sorted = None  # the last sorted generation; tell() rebuilds it
    lean.logger = None  # a data logger that holds ``es`` itself (plots only)
    return pickle.dumps(lean, protocol=pickle.HIGHEST_PROTOCOL)


class CMAES(OnPolicyAgent):
    """CMA-ES agent (`maisac.agent.OnPolicyAgent`: `maisac.train.train` calls ``learn_epoch``
    once per epoch, with the return of the candidate just played)."""

    algorithm = "cmaes"
    metric_names = ("sigma", "generation", "candidate", "best_return", "generation_mean_return")
    """What `learn_epoch` reports (the columns of metrics.csv after the environment's)."""

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        cfg: CMAESConfig | None = None,
        *,
        seed: int = 0,
        device: str | torch.device = "cpu",
    ) -> None:
        super().__init__(obs_dim, act_dim, device)
        self.cfg = cfg = cfg if cfg is not None else CMAESConfig()
        init_seed, es_seed = seed_streams(seed, 0xC3A)
        with seeded_init(init_seed):
            self.policy = DeterministicActor(obs_dim, act_dim, cfg.hidden)  # candidate x_i
        self.policy.requires_grad_(False).to(self.device)
        self.policy_mean = copy.deepcopy(self.policy)  # the distribution mean m
        x0 = self._get_weights(self.policy)
        self.n_params = x0.size
        options = {
            "CMA_diagonal": cfg.diagonal,
            "randn": StandardNormal(np.random.default_rng(es_seed)),
            "seed": float("nan"),  # cma: "do nothing" to the global numpy RNG
            "verbose": -9,
            "verb_disp": 0,
            "verb_log": 0,  # no outcmaes/ files
        }
        if cfg.popsize is not None:
            options["popsize"] = cfg.popsize
        self.es = cma.CMAEvolutionStrategy(x0, cfg.sigma0, options)
        self.popsize = int(self.es.popsize)
        self.returns: list[float] = []  # R(x_i) of this generation's candidates played so far
        self.last_generation_mean = float("nan")  # mean R of the last told generation
        self._start_generation()

    # ------------------------------------------------------------------ weights <-> vectors
    @staticmethod
    def _get_weights(net: torch.nn.Module) -> np.ndarray:
        vec = torch.nn.utils.parameters_to_vector(net.parameters())
        return vec.detach().double().cpu().numpy()

    def _set_weights(self, net: torch.nn.Module, x: np.ndarray) -> None:
        vec = torch.as_tensor(x, dtype=torch.float32, device=self.device)
        torch.nn.utils.vector_to_parameters(vec, net.parameters())

    def _start_generation(self) -> None:
        """Snapshot the strategy (for checkpoints), ask lambda candidates, load the first."""
        self._snapshot = _pickle_strategy(self.es)
        self.candidates = np.asarray(self.es.ask(), dtype=np.float64)  # [lambda, n]
        self.returns = []
        self._set_weights(self.policy_mean, self.es.mean)
        self._set_weights(self.policy, self.candidates[0])

    @property
    def sigma(self) -> float:
        """The current step size sigma."""
        return float(self.es.sigma)

    # ------------------------------------------------------------------ acting and learning
    def act_batch(self, obs: Tensor, deterministic: bool) -> Tensor:
        """Actions in [-1, 1], [B, A]: the current candidate's mu_{x_i}(s), or the mean's
        mu_m(s) if ``deterministic``."""
        return (self.policy_mean if deterministic else self.policy)(obs)

    def learn_epoch(self, rollout: Rollout) -> tuple[dict[str, float], int]:
        """`tell_return` of the epoch's cumulative reward ``rollout.reward_sum`` (the episode the
        current candidate played)."""
        return self.tell_return(rollout.reward_sum)

    def tell_return(self, episode_return: float) -> tuple[dict[str, float], int]:
        """Record R of the candidate that played this epoch. After the generation's last
        candidate: tell cma (-R, it minimises), ask the next generation.

        Returns metrics (sigma; generation: completed ones; candidate: index just played;
        best_return: best R told so far; generation_mean_return: of the last told generation,
        NaN before) and 1 if a generation was told, else 0.
        """
        candidate = len(self.returns)
        self.returns.append(float(episode_return))
        told = 0
        if len(self.returns) == self.popsize:
            self.es.tell(list(self.candidates), [-r for r in self.returns])
            self.last_generation_mean = float(np.mean(self.returns))
            told = 1
            self._start_generation()
        else:
            self._set_weights(self.policy, self.candidates[len(self.returns)])
        best = self.es.best.f
        out = {
            "sigma": self.sigma,
            "generation": float(self.es.countiter),
            "candidate": float(candidate),
            "best_return": -float(best) if best is not None and np.isfinite(best) else np.nan,
            "generation_mean_return": self.last_generation_mean,
        }
        return {name: float(v) for name, v in out.items()}, told

    # ------------------------------------------------------------------ persistence
    def state_dict(self) -> dict[str, Any]:
        """The strategy at the start of this generation (pickled bytes) and the returns since."""
        return {
            "strategy_at_generation_start": self._snapshot,
            "returns": list(self.returns),
            "n_params": self.n_params,
            "last_generation_mean": self.last_generation_mean,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore from `state_dict`: unpickle, re-ask the same candidates, load the next one.
        A checkpoint of another network size raises ``ValueError``."""
        if int(state["n_params"]) != self.n_params:
            raise ValueError(
                f"CMA-ES dimension mismatch: checkpoint {state['n_params']}, now {self.n_params}"
            )
        self.es = pickle.loads(state["strategy_at_generation_start"])
        self.popsize = int(self.es.popsize)
        self._start_generation()
        self.returns = [float(r) for r in state["returns"]]
        self.last_generation_mean = float(state["last_generation_mean"])
        self._set_weights(self.policy, self.candidates[len(self.returns)])

    def parameters_vector(self) -> Tensor:
        """m, the current candidate x_i, sigma and the per-weight standard deviations of the
        search distribution (sigma sqrt(diag C)) as one float64 vector."""
        parts = [
            np.asarray(self.es.mean, dtype=np.float64),
            self.candidates[len(self.returns)],
            np.array([self.sigma]),
            np.asarray(self.es.stds, dtype=np.float64).reshape(-1),
        ]
        return torch.from_numpy(np.concatenate(parts))
