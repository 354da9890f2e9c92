"""Small test utilities shared by several test files (imported as ``helpers``)."""

from __future__ import annotations

import gymnasium as gym

SMALL = dict(
    hidden=(16, 16),
    batch_size=8,
    buffer_size=500,
    learning_starts=10,
    steps_per_epoch=8,
    updates_per_epoch=8,
    epochs=5,
)
"""Off-policy settings (SAC, DDPG) for tests on Pendulum: 5 epochs of 8 steps, 8 updates each
after a 10-step warm-up, about a second."""


class CrashAt(gym.Wrapper):
    """Raises after ``n`` environment steps: a run stopped in the middle of an epoch."""

    def __init__(self, env, n):
        super().__init__(env)
        self.n, self.k = n, 0

    def step(self, action):
        self.k += 1
        if self.k == self.n:
            raise KeyboardInterrupt("stopped by the test")
        return self.env.step(action)


def flight_for(beam_action: str) -> str:
    """The default flight reading where it can run, else the heuristic's (``"residual"``): the
    default ``"ascent"`` needs beams computed from the slot, so a test of the paper's free beams
    (``beam_action="absolute"``) flies the heuristic's flight."""
    from maisac.config import ScenarioConfig

    return "residual" if beam_action == "absolute" else ScenarioConfig.flight_action
