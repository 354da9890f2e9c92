"""Shared test settings: one hypothesis profile (no deadline, modest example counts).

The physics tests run on 2 shared CPU cores, so property tests keep their example counts small
and torch uses one thread; each test that needs more or fewer examples says so itself.
"""

import torch
from hypothesis import HealthCheck, settings

settings.register_profile(
    "maisac",
    deadline=None,
    max_examples=30,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile("maisac")

torch.set_num_threads(1)
