"""Profiles: how long and how big a run is, one table for ``maisac train`` and ``maisac reproduce``.

A profile names a training length, hyperparameter and scenario overrides, and the number of
evaluation episodes; each name means the same in both commands (and in `maisac.experiments`):

======== ======== ============================================================================
name     epochs   what it is for
======== ======== ============================================================================
smoke    2        seconds: 5-slot episodes, 16x16 networks, the ascent's starts scored
                  without Adam steps; checks the plumbing (tests, CI)
quick30  30       the ``reproduce`` figures of docs/results.md: minutes a SAC run on one core
quick    100      the training runs of docs/results.md: about 24 minutes of SAC training on one core
paper    1200     the paper's budget: hours a run on a CPU
======== ======== ============================================================================

A profile sets a run's budget only: its epochs and evaluation episodes, and for ``smoke`` tiny
networks and episodes and a cheaper flight search (CMA-ES's population is sized to the epochs).
What a task needs of the learners is its preset (`maisac.presets`). Explicit options win over a
profile (``--epochs``, ``--hp``, ``--set``). ``maisac train`` without ``--profile`` trains
``quick``; the paper's 1200 epochs are ``--profile paper``. ``maisac reproduce`` asks for one.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

__all__ = ["Profile", "PROFILES", "DEFAULT_TRAIN_PROFILE"]


@dataclass(frozen=True)
class Profile:
    """How long a run trains, what it overrides, and how many episodes evaluate it."""

    epochs: int
    eval_episodes: int
    """Episodes of each evaluation: ``maisac reproduce``'s final one, and the default of
    ``maisac train --eval-episodes`` on the maisac environment (other tasks: 10)."""
    scenario: tuple[tuple[str, Any], ...] = ()
    """Scenario overrides (e.g. shorter episodes for smoke)."""
    eval_every: int = 10
    """The default of ``maisac train --eval-every``: epochs between the periodic evaluations
    (the eval_* columns of metrics.csv, a curve only: no checkpoint is chosen by them)."""
    hyperparameters: tuple[tuple[str, Any], ...] = ()
    """Hyperparameter overrides, applied where the learner's config has the field."""
    summary: str = ""
    """One line for ``--help``."""


PROFILES: dict[str, Profile] = {
    # Seconds: tiny networks and episodes; checks the plumbing, not the learning. PPO's rollout
    # is the episode (5 slots, one minibatch); CMA-ES tells its one generation of 2. The
    # "ascent" flight scores its starting commands without Adam steps (a forward pass instead
    # of ten forward and backward ones: the figures' smoke runs took 4.6 times as long with
    # them).
    "smoke": Profile(
        epochs=2,
        eval_episodes=1,
        scenario=(("episode_slots", 5), ("flight_ascent_steps", 0)),
        hyperparameters=(
            ("hidden", (16, 16)),
            ("batch_size", 8),
            ("learning_starts", 4),
            ("buffer_size", 1000),
            ("popsize", 2),
            ("epochs_per_wave", 1),  # each of its 2 epochs plays its own episodes
        ),
        summary="2 epochs of 5-slot episodes, 16x16 networks: seconds (tests, CI)",
    ),
    # Minutes per run on a 2-core CPU: 30 epochs of the default scenario (SAC and DDPG play four
    # episodes an epoch on maisac, all 120 at once at epoch 1 under the `maisac` preset's waves
    # of 50 epochs, so their training curves have one point a run, `--hp epochs_per_wave=10`
    # gives three; PPO and CMA-ES play one an epoch); docs/results.md's `maisac reproduce`
    # figures. CMA-ES gets 10 candidates per generation (3 generations)
    # instead of cma's default 40 (not one generation). 100 evaluation episodes (played at once,
    # seconds): one episode's return ranges over thousands with its random layout, so fewer
    # cannot rank policies (docs/results.md).
    "quick30": Profile(
        epochs=30,
        eval_episodes=100,
        hyperparameters=(("popsize", 10),),
        summary="30 epochs of the default scenario (the figures of docs/results.md): minutes a run",
    ),
    # The training runs of docs/results.md: 100 epochs of the default scenario (SAC: 400
    # episodes, 200 at once every 50 epochs under the maisac preset); the curve evaluated every
    # 50 epochs (2 evaluations of 100 episodes, minutes each under the default "ascent" flight:
    # every 20 epochs until 2026-12-23, when an evaluation took ~40 s); CMA-ES 10 generations
    # of 10. Its minutes are measured in docs/results.md ("Speed at these defaults").
    "quick": Profile(
        epochs=100,
        eval_episodes=100,
        eval_every=50,
        hyperparameters=(("popsize", 10),),
        summary="100 epochs of the default scenario (docs/results.md's training runs): ~30 min",
    ),
    # The paper: 1200 epochs (hours per run on a CPU), every other setting the defaults'.
    "paper": Profile(
        epochs=1200,
        eval_episodes=100,
        summary="the paper's 1200 epochs, every setting the defaults': hours a run",
    ),
}
"""The profiles, by name (module docstring)."""

DEFAULT_TRAIN_PROFILE = "quick"
"""``maisac train`` without ``--profile``: 100 epochs, minutes on a CPU (``--profile paper`` for
the paper's 1200)."""
