"""The learners the loop knows, and the one place their settings come from.

A learner's hyperparameters are resolved in one order, here and nowhere else
(`learner_config`):

1. the learner's own dataclass defaults: plain SAC, DDPG, PPO and CMA-ES as their papers describe
   them (`maisac.sac.SACConfig`, ...);
2. a named **preset**, the settings a task needs (`PRESETS`); ``maisac train`` and
   ``maisac reproduce`` take the task's own (`TASK_PRESETS`: ``maisac`` on maisac/MAISAC-v0, none
   elsewhere) unless ``--preset`` names another or ``none``; the name is saved in run.json;
3. a profile's budget (`maisac.profiles.Profile`: the epochs, and for ``smoke`` tiny networks);
4. the user's own ``--hp KEY=VALUE`` and ``--epochs``.

Each step applies a setting only to a learner whose config has the field (PPO has no replay
buffer, CMA-ES no discount).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from maisac.cmaes import CMAES, CMAESConfig
from maisac.ddpg import DDPG, DDPGConfig
from maisac.env import ENV_ID
from maisac.ppo import PPO, PPOConfig
from maisac.sac import SAC, SACConfig

__all__ = [
    "ALGORITHMS",
    "Preset",
    "PRESETS",
    "TASK_PRESETS",
    "task_preset",
    "preset_settings",
    "learner_config",
]

ALGORITHMS: dict[str, tuple[type, type]] = {
    "sac": (SACConfig, SAC),
    "ddpg": (DDPGConfig, DDPG),
    "ppo": (PPOConfig, PPO),
    "cmaes": (CMAESConfig, CMAES),
}
"""Learners the loop and the CLI know: name -> (hyperparameter dataclass, agent class)."""


@dataclass(frozen=True)
class Preset:
    """A task's learner settings, applied over every learner's defaults where it has the field."""

    settings: tuple[tuple[str, Any], ...]
    summary: str
    """One line for ``--help`` and the docs."""


PRESETS: dict[str, Preset] = {
    # The maisac task (model.md §10, docs/results.md):
    # - gamma 0.9, not 0.99: the power split decides only the slot's own reward; with 0.99 the
    #   critic's Q is about 100 rewards and the part the power moves about 1 % of it, with 0.9
    #   about 10 %;
    # - SAC's and DDPG's policy loss takes the slot's reward from the environment's model of the
    #   slot, at the policy's own action, on every entry but the velocity (the critics' gradient
    #   on the power logits was at chance level), with the sensing step seen through a 1 dB
    #   logistic, on 64 rows of each batch (the slot's model recomputes the WMMSE beams);
    # - the policy's step (24)-(25) at every second update, the critics' at every one
    #   (``policy_delay=2``, TD3's delayed policy update): the policy's step with the slot
    #   model's loss was 70 % of an update, and at 64 rows a delayed update costs three quarters
    #   of an every-update one at 16 rows (docs/results.md, "The policy's step every second
    #   update");
    # - four episodes (four random layouts) an epoch, played at once, before the same K = 200
    #   updates: with one, the policy fitted the layouts of its buffer;
    # - fifty epochs' episodes (200) played as one wave at the first epoch of every 50: the
    #   default "ascent" flight's step of 64 copies costs 2.6 times one of 4; the other 49
    #   epochs only update. With the delay, a `quick` run trained in 24.0 minutes on one idle
    #   core (every update's policy step and 16 rows: 30.6; 64 rows and waves of 16 epochs:
    #   37.5; the residual flight's: 22.4).
    "maisac": Preset(
        settings=(
            ("gamma", 0.9),
            ("reward_grad_actor", True),
            ("reward_grad_step_db", 1.0),
            ("reward_grad_batch", 64),
            ("policy_delay", 2),
            ("episodes_per_epoch", 4),
            ("epochs_per_wave", 50),
        ),
        summary="maisac/MAISAC-v0: gamma 0.9, the slot's reward in the policy loss (64 rows a "
        "batch), the policy stepped every second update, four episodes an epoch, fifty epochs' "
        "episodes played at once",
    ),
}
"""The named presets (module docstring)."""

TASK_PRESETS: dict[str, str] = {ENV_ID: "maisac"}
"""The preset a task takes unless told otherwise: env id -> preset name."""


def task_preset(env_id: str) -> str | None:
    """The preset ``env_id`` takes by default (`TASK_PRESETS`), None for a task without one."""
    return TASK_PRESETS.get(env_id)


def _fields(algorithm: str) -> set[str]:
    if algorithm not in ALGORITHMS:
        raise ValueError(f"algorithm: must be one of {sorted(ALGORITHMS)}, got {algorithm!r}")
    return {f.name for f in dataclasses.fields(ALGORITHMS[algorithm][0])}


def preset_settings(algorithm: str, preset: str | None) -> dict[str, Any]:
    """The settings of ``preset`` (None: none) that ``algorithm``'s config has."""
    if preset is None:
        return {}
    if preset not in PRESETS:
        raise ValueError(f"preset: must be one of {sorted(PRESETS)} or None, got {preset!r}")
    names = _fields(algorithm)
    return {k: v for k, v in PRESETS[preset].settings if k in names}


def learner_config(
    algorithm: str,
    preset: str | None = None,
    budget: dict[str, Any] | None = None,
    overrides: dict[str, Any] | None = None,
) -> Any:
    """``algorithm``'s config: its defaults < ``preset`` < ``budget`` (a profile's epochs and
    sizes, applied where the config has the field) < ``overrides`` (the user's ``--hp``, every
    key a field: an unknown one is a ``ValueError`` naming it and the known ones)."""
    names = _fields(algorithm)
    hp = preset_settings(algorithm, preset)
    hp.update({k: v for k, v in (budget or {}).items() if k in names})
    unknown = sorted(set(overrides or {}) - names)
    if unknown:
        raise ValueError(
            f"unknown {algorithm} hyperparameter(s) {unknown}; known: {', '.join(sorted(names))}"
        )
    hp.update(overrides or {})
    return ALGORITHMS[algorithm][0](**hp)
