"""Tests of the UAV kinematics (maisac/flight.py): hand cases of (17e-17i) and the circle."""

from __future__ import annotations

import math

import numpy as np
import torch
from hypothesis import given
from hypothesis import strategies as st

from maisac.flight import circle_positions, fly

F64 = torch.float64
BOX = dict(v_max=4.0, guidance_gain=0.5, area=500.0, z_min=80.0, z_max=120.0)


def t64(x):
    return torch.tensor(x, dtype=F64)


def test_no_command_no_guidance_stays():
    pos = t64([[100.0, 200.0, 90.0]])
    np.testing.assert_array_equal(
        fly(pos, torch.zeros(1, 3, dtype=F64), torch.zeros(1, 3, dtype=F64), **BOX), pos
    )


def test_hand_cases():
    pos = t64([[100.0, 200.0, 100.0]])
    zero = torch.zeros(1, 3, dtype=F64)
    # a short command is taken as it is: V * v = (2, 0, 0)
    out = fly(pos, t64([[0.5, 0.0, 0.0]]), zero, **BOX)
    np.testing.assert_allclose(out, [[102.0, 200.0, 100.0]])
    # guidance adds g F: V (g F + v) = 4 (0.5 * (0, 1, 0) + 0) = (0, 2, 0)
    out = fly(pos, zero, t64([[0.0, 1.0, 0.0]]), **BOX)
    np.testing.assert_allclose(out, [[100.0, 202.0, 100.0]])
    # a long command is cut to V along its own direction (17i): (1, 1, 0) -> 4 / sqrt(2) each
    out = fly(pos, t64([[1.0, 1.0, 0.0]]), zero, **BOX)
    np.testing.assert_allclose(out, [[100 + 2 * math.sqrt(2), 200 + 2 * math.sqrt(2), 100.0]])
    # the box (17e-17g): the area edge and the altitude floor
    out = fly(t64([[499.0, 1.0, 81.0]]), t64([[1.0, -1.0, -1.0]]), zero, **BOX)
    assert out[0, 0] == 500.0 and out[0, 1] == 0.0 and out[0, 2] == 80.0


@given(
    st.lists(st.floats(-3, 3), min_size=3, max_size=3),
    st.lists(st.floats(-3, 3), min_size=3, max_size=3),
    st.lists(st.floats(0, 500), min_size=2, max_size=2),
    st.floats(80, 120),
)
def test_displacement_within_v_and_positions_within_the_box(v, f, xy, z):
    pos = t64([[*xy, z]])
    out = fly(pos, t64([v]), t64([f]), **BOX)
    assert torch.linalg.vector_norm(out - pos) <= 4.0 * (1 + 1e-12)
    assert (out[0, :2] >= 0).all() and (out[0, :2] <= 500).all()
    assert 80 <= out[0, 2] <= 120


def test_circle_speed_radius_height_and_phases():
    c = dict(radius=150.0, height=100.0, speed=4.0, centre=250.0)
    p0, p1 = circle_positions(0, 3, **c), circle_positions(1, 3, **c)
    assert p0.shape == (3, 3)
    np.testing.assert_allclose(torch.linalg.vector_norm(p0[:, :2] - 250.0, dim=-1), 150.0)
    np.testing.assert_allclose(p0[:, 2], 100.0)
    np.testing.assert_allclose(p0[0], [400.0, 250.0, 100.0])  # phase 0
    ang = torch.atan2(p0[:, 1] - 250, p0[:, 0] - 250)
    np.testing.assert_allclose(torch.remainder(ang.diff(), 2 * math.pi), 2 * math.pi / 3)
    # one slot moves each UAV along an arc of V = 4 m (its chord is a hair shorter)
    chord = torch.linalg.vector_norm(p1 - p0, dim=-1)
    np.testing.assert_allclose(chord, 2 * 150 * math.sin(4 / 300), rtol=1e-12)
    # a zero radius parks every UAV above the centre
    np.testing.assert_allclose(circle_positions(5, 2, **{**c, "radius": 0.0})[:, :2], 250.0)
    assert circle_positions(0, 3, **c, dtype=torch.float32).dtype == torch.float32
