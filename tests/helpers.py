"""Small test utilities shared by several test files (imported as ``helpers``)."""

from __future__ import annotations

import gymnasium as gym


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
