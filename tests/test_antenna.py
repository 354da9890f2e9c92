"""Antenna model (model.md §3): eq. (4) rotation, eq. (5) compensation, array axis, eq. (6)
steering, fixed and movable antenna positions.

References are independent of maisac: scipy's `Rotation`, the paper's printed matrix and its
five-case f(P, Q) transcribed by hand, numpy for the steering phases.
"""

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from maisac.antenna import (
    COMPENSATIONS,
    aperture_action,
    aperture_positions,
    array_axis,
    compensation_angle,
    cos_steering,
    fa_positions,
    ma_action,
    ma_positions,
    rotation_matrix,
    steering_vector,
)

F64 = torch.float64
LAMBDA = 0.125


def t64(x):
    return torch.as_tensor(x, dtype=F64)


def paper_eq4(phi, psi, vs):
    """Eq. (4) exactly as printed in the paper (phi roll, psi pitch, varsigma yaw)."""
    c, s = math.cos, math.sin
    return np.array(
        [
            [
                c(psi) * c(vs),
                c(vs) * s(psi) * s(phi) - s(vs) * c(phi),
                c(vs) * s(psi) * c(phi) + s(vs) * s(phi),
            ],
            [
                c(psi) * s(vs),
                s(vs) * s(psi) * s(phi) + c(vs) * c(phi),
                s(vs) * s(psi) * c(phi) - c(vs) * s(phi),
            ],
            [-s(psi), s(phi) * c(psi), c(phi) * c(psi)],
        ]
    )


def paper_f(P, Q):
    """The five cases of eq. (5), transcribed (P = Q = 0: no rotation, model.md §3)."""
    if Q > 0:
        return math.atan(P / Q)
    if Q < 0:
        return math.atan(P / Q) + (math.pi if P >= 0 else -math.pi)
    if P > 0:
        return math.pi / 2
    if P < 0:
        return -math.pi / 2
    return 0.0


angles60 = st.floats(-math.pi / 3, math.pi / 3)  # within +-60 deg
any_iota = st.floats(-2 * math.pi, 2 * math.pi)


# ---------------------------------------------------------------------------- eq. (4)


def test_rotation_matches_paper_printed_matrix():
    rng = np.random.default_rng(0)
    for roll, pitch, yaw in rng.uniform(-math.pi, math.pi, size=(20, 3)):
        R = rotation_matrix(t64(roll), t64(pitch), t64(yaw)).numpy()
        np.testing.assert_allclose(R, paper_eq4(roll, pitch, yaw), atol=1e-14)


@settings(max_examples=40)
@given(roll=angles60, pitch=angles60, yaw=st.floats(-math.pi, math.pi))
def test_rotation_matches_scipy_intrinsic_zyx(roll, pitch, yaw):
    # R = R_z(yaw) R_y(pitch) R_x(roll): intrinsic Z-Y'-X'' (capital letters in scipy), which is
    # the same matrix as extrinsic x-y-z with the angles in the order roll, pitch, yaw.
    R = rotation_matrix(t64(roll), t64(pitch), t64(yaw)).numpy()
    np.testing.assert_allclose(
        R, Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix(), atol=1e-14
    )
    np.testing.assert_allclose(
        R, Rotation.from_euler("xyz", [roll, pitch, yaw]).as_matrix(), atol=1e-14
    )


def test_rotation_single_axis_hand_cases():
    z, q = t64(0.0), t64(math.pi / 2)
    e_x, e_y, e_z = np.eye(3)
    # +90 deg: roll (about x) takes y to z, pitch (about y) takes z to x, yaw (about z) x to y
    np.testing.assert_allclose(rotation_matrix(q, z, z).numpy() @ e_y, e_z, atol=1e-15)
    np.testing.assert_allclose(rotation_matrix(z, q, z).numpy() @ e_z, e_x, atol=1e-15)
    np.testing.assert_allclose(rotation_matrix(z, z, q).numpy() @ e_x, e_y, atol=1e-15)
    np.testing.assert_array_equal(rotation_matrix(z, z, z).numpy(), np.eye(3))


def test_rotation_broadcasts_and_is_proper():
    g = torch.Generator().manual_seed(1)
    roll = torch.randn(2, 1, generator=g, dtype=F64)
    pitch = torch.randn(1, 5, generator=g, dtype=F64)
    yaw = t64(0.7)
    R = rotation_matrix(roll, pitch, yaw)
    assert R.shape == (2, 5, 3, 3)
    eye = torch.eye(3, dtype=F64).expand(2, 5, 3, 3)
    torch.testing.assert_close(R @ R.transpose(-1, -2), eye)
    torch.testing.assert_close(torch.linalg.det(R), torch.ones(2, 5, dtype=F64))
    for i in range(2):
        for j in range(5):
            torch.testing.assert_close(R[i, j], rotation_matrix(roll[i, 0], pitch[0, j], yaw))


# ---------------------------------------------------------------------------- eq. (5), axis


def test_compensation_angle_matches_paper_five_cases():
    rng = np.random.default_rng(2)
    for roll, pitch, yaw, iota in rng.uniform(-1.0, 1.0, size=(50, 4)) * [1, 1, 3, 3]:
        Rn = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()
        v = np.array([math.cos(iota), math.sin(iota), 0.0])
        P = -(Rn @ v)[2]
        Q = np.cross(Rn @ np.array([0.0, 0.0, 1.0]), Rn @ v)[2]
        mu = compensation_angle(t64(Rn), t64(iota)).item()
        assert mu == pytest.approx(paper_f(P, Q), abs=1e-12)


@pytest.mark.parametrize("mode", COMPENSATIONS)
@pytest.mark.parametrize("iota", [0.0, 0.5, 1.5, 2.0, 3.0, math.pi, -2.5, 4.0])
def test_zero_attitude_no_compensation(iota, mode):
    R = rotation_matrix(t64(0.0), t64(0.0), t64(0.0))
    assert compensation_angle(R, iota).item() == 0.0
    np.testing.assert_allclose(
        array_axis(R, iota, mode).numpy(), [math.cos(iota), math.sin(iota), 0.0], atol=1e-15
    )


@pytest.mark.parametrize("mode", COMPENSATIONS)
@pytest.mark.parametrize("iota", [-0.5, -1.5, 2 * math.pi - 0.5])
def test_zero_attitude_no_compensation_iota_in_fourth_quadrant(iota, mode):
    R = rotation_matrix(t64(0.0), t64(0.0), t64(0.0))
    assert compensation_angle(R, iota).item() == 0.0
    np.testing.assert_allclose(
        array_axis(R, iota, mode).numpy(), [math.cos(iota), math.sin(iota), 0.0], atol=1e-15
    )


@pytest.mark.parametrize(
    "yaw, iota",
    [
        (0.3, 0.0),
        (0.3, 1.0),
        (-0.3, 1.0),
        (0.3, -1.0),  # regression: signed zeros gave atan2(-0., -0.) = -pi
        (-2.0, 2.5),
    ],
)
@pytest.mark.parametrize("mode", COMPENSATIONS)
def test_yaw_only_keeps_the_array_level_and_turns_it(yaw, iota, mode):
    # Pure yaw leaves the body plane horizontal: P = Q = 0, no compensation, axis = R_z(yaw) v.
    R = rotation_matrix(t64(0.0), t64(0.0), t64(yaw))
    assert compensation_angle(R, iota).item() == 0.0
    np.testing.assert_allclose(
        array_axis(R, iota, mode).numpy(),
        [math.cos(iota + yaw), math.sin(iota + yaw), 0.0],
        atol=1e-15,
    )


def test_pitch_only_hand_case():
    # Pitch psi about y, iota = 0: u = R e_x = (cos psi, 0, -sin psi), a = (sin psi, 0, cos psi);
    # P = sin psi, Q = 0, mu = pi/2, and the only level direction in the tilted plane is e_y.
    psi = 0.2
    R = rotation_matrix(t64(0.0), t64(psi), t64(0.0))
    assert compensation_angle(R, 0.0).item() == pytest.approx(math.pi / 2, abs=1e-15)
    np.testing.assert_allclose(
        array_axis(R, 0.0, "body_normal").numpy(), [0.0, 1.0, 0.0], atol=1e-15
    )
    # The level Reading (the default) projects u on the ground instead: e_x, the hovering axis.
    np.testing.assert_allclose(array_axis(R, 0.0).numpy(), [1.0, 0.0, 0.0], atol=1e-15)


def test_roll_only_hand_case():
    # Roll about x with iota = 0: the array along x stays level, mu = 0, axis = e_x.
    R = rotation_matrix(t64(0.2), t64(0.0), t64(0.0))
    assert compensation_angle(R, 0.0).item() == pytest.approx(0.0, abs=1e-15)
    for mode in COMPENSATIONS:
        np.testing.assert_allclose(array_axis(R, 0.0, mode).numpy(), [1.0, 0.0, 0.0], atol=1e-15)


@settings(max_examples=60)
@given(roll=angles60, pitch=angles60, yaw=angles60, iota=any_iota)
def test_axis_is_unit_level_and_r_v_rotated_about_body_normal(roll, pitch, yaw, iota):
    R = rotation_matrix(t64(roll), t64(pitch), t64(yaw))
    axis = array_axis(R, iota, "body_normal").numpy()
    mu = compensation_angle(R, iota).item()
    assert np.linalg.norm(axis) == pytest.approx(1.0, abs=1e-12)
    assert abs(axis[2]) < 1e-12
    # Independent reference: scipy's rotation of u = R v about a = R e_z by mu.
    Rn = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()
    u = Rn @ np.array([math.cos(iota), math.sin(iota), 0.0])
    a = Rn[:, 2]
    np.testing.assert_allclose(axis, Rotation.from_rotvec(mu * a).apply(u), atol=1e-12)


@pytest.mark.parametrize("mode", COMPENSATIONS)
def test_axis_batched_equals_looped(mode):
    g = torch.Generator().manual_seed(3)
    att = torch.randn(4, 3, 3, generator=g, dtype=F64) * 0.1  # [B, N, (roll, pitch, yaw)]
    iota = torch.tensor([0.0, 0.4, -2.0], dtype=F64)  # [N]
    R = rotation_matrix(att[..., 0], att[..., 1], att[..., 2])
    axis = array_axis(R, iota, mode)
    mu = compensation_angle(R, iota)
    assert axis.shape == (4, 3, 3) and mu.shape == (4, 3)
    for b in range(4):
        for n in range(3):
            torch.testing.assert_close(axis[b, n], array_axis(R[b, n], iota[n], mode))
            torch.testing.assert_close(mu[b, n], compensation_angle(R[b, n], iota[n]))


# ---------------------------------------------------------------------------- cos theta, eq. (6)


def test_cos_steering_hand_cases():
    uav = t64([[0.0, 0.0, 100.0]])
    axis = t64([[1.0, 0.0, 0.0]])
    pts = t64([[0.0, 0.0, 0.0], [100.0, 0.0, 0.0], [-100.0, 0.0, 0.0], [0.0, 50.0, 0.0]])
    c = cos_steering(axis, uav, pts)
    assert c.shape == (1, 4)
    np.testing.assert_allclose(c.numpy()[0], [0.0, 1 / math.sqrt(2), -1 / math.sqrt(2), 0.0])


def test_cos_steering_against_numpy_loop():
    rng = np.random.default_rng(4)
    uav = rng.uniform([0, 0, 80], [500, 500, 120], size=(2, 3, 3))
    pts = np.concatenate([rng.uniform(0, 500, size=(2, 5, 2)), np.zeros((2, 5, 1))], axis=-1)
    ang = rng.uniform(-math.pi, math.pi, size=(2, 3))
    axis = np.stack([np.cos(ang), np.sin(ang), np.zeros_like(ang)], axis=-1)
    c = cos_steering(t64(axis), t64(uav), t64(pts)).numpy()
    assert c.shape == (2, 3, 5)
    for b in range(2):
        for n in range(3):
            for k in range(5):
                d = pts[b, k] - uav[b, n]
                assert c[b, n, k] == pytest.approx(axis[b, n] @ d / np.linalg.norm(d), abs=1e-14)


def test_one_antenna_at_centre_gives_one():
    a = steering_vector(t64([[0.0]]), t64([[-1.0, -0.3, 0.0, 0.8, 1.0]]), LAMBDA)
    assert a.shape == (1, 5, 1)
    torch.testing.assert_close(a, torch.ones(1, 5, 1, dtype=torch.complex128))


def test_boresight_gives_all_ones():
    r = t64([[-0.6, -0.1, 0.05, 0.6]])
    a = steering_vector(r, t64([[0.0]]), LAMBDA)
    torch.testing.assert_close(a, torch.ones(1, 1, 4, dtype=torch.complex128))


def test_user_on_array_axis_gives_phases_2pi_r_over_lambda():
    r = np.array([-0.5, -0.2, 0.03, 0.41])
    uav = t64([[10.0, 20.0, 100.0]])
    axis = t64([[math.cos(0.7), math.sin(0.7), 0.0]])
    # one point along +axis, one along -axis (cos theta = +1, -1)
    pts = uav + t64([[300.0], [-80.0]]) * axis
    a = steering_vector(t64(r[None]), cos_steering(axis, uav, pts), LAMBDA).numpy()
    np.testing.assert_allclose(a[0, 0], np.exp(1j * 2 * np.pi * r / LAMBDA), atol=1e-12)
    np.testing.assert_allclose(a[0, 1], np.exp(-1j * 2 * np.pi * r / LAMBDA), atol=1e-12)


def test_steering_unit_modulus_shape_and_numpy_reference():
    rng = np.random.default_rng(5)
    r = rng.uniform(-0.6, 0.6, size=(3, 4))  # [N, M]
    cos_t = rng.uniform(-1, 1, size=(7, 3, 5))  # [B, N, K]
    a = steering_vector(t64(r), t64(cos_t), LAMBDA)
    assert a.shape == (7, 3, 5, 4)
    ref = np.exp(1j * 2 * np.pi / LAMBDA * cos_t[..., None] * r[None, :, None, :])
    np.testing.assert_allclose(a.numpy(), ref, atol=1e-12)
    np.testing.assert_allclose(np.abs(a.numpy()), 1.0, atol=1e-14)


@pytest.mark.parametrize("real, cplx", [(torch.float32, torch.complex64), (F64, torch.complex128)])
def test_steering_dtype_follows_input(real, cplx):
    r = torch.zeros(2, 3, dtype=real)
    c = torch.zeros(2, 4, dtype=real)
    assert steering_vector(r, c, LAMBDA).dtype == cplx
    R = rotation_matrix(*(torch.zeros(2, dtype=real),) * 3)
    assert R.dtype == real
    assert array_axis(R, 0.3).dtype == real
    assert compensation_angle(R, 0.3).dtype == real
    assert cos_steering(array_axis(R, 0.3), torch.ones(2, 3, dtype=real), c[..., :3]).dtype == real


# ---------------------------------------------------------------------------- positions


def test_fa_positions_hand_case():
    r = fa_positions(4, 0.0625, dtype=F64)
    np.testing.assert_allclose(r.numpy(), [-0.09375, -0.03125, 0.03125, 0.09375])
    assert r.dtype == F64
    assert fa_positions(1, 0.0625).tolist() == [0.0]


@pytest.mark.parametrize("M", [2, 3, 5, 8])
def test_fa_positions_symmetric_uniform(M):
    r = fa_positions(M, 0.1, dtype=F64)
    torch.testing.assert_close(r, -r.flip(0))
    torch.testing.assert_close(r.diff(), torch.full((M - 1,), 0.1, dtype=F64))


def test_fa_positions_refuses_no_antenna():
    with pytest.raises(ValueError, match="M"):
        fa_positions(0, 0.1)


@st.composite
def ma_case(draw):
    M = draw(st.integers(1, 8))
    d_min = draw(st.floats(1e-3, 0.3))
    slack = draw(st.one_of(st.just(0.0), st.floats(0.0, 1.0)))
    d_off = (M - 1) * d_min / 2 + slack
    if d_off == 0.0:  # M = 1 with no slack: no rail at all
        d_off = d_min
    # actions outside [-1, 1] and ties (values drawn from a small set repeat often)
    value = st.one_of(st.floats(-3.0, 3.0), st.sampled_from([-1.0, 0.0, 0.5, 1.0]))
    action = draw(st.lists(value, min_size=M, max_size=M))
    return M, d_off, d_min, action


@settings(max_examples=80)
@given(case=ma_case())
def test_ma_positions_meet_17c_17d_for_any_action(case):
    M, d_off, d_min, action = case
    r = ma_positions(t64(action), d_off, d_min).numpy()
    assert r.shape == (M,)
    tol = 1e-12 * max(1.0, d_off)
    assert r[0] >= -d_off - tol  # (17c)
    assert r[-1] <= d_off + tol
    assert np.all(np.diff(r) >= d_min - tol)  # (17d), hence sorted and strictly increasing


def test_ma_positions_extreme_actions_pack_to_the_ends():
    d_off, d_min = 0.625, 0.0625
    steps = np.arange(4) * d_min
    left = ma_positions(torch.full((4,), -1.0, dtype=F64), d_off, d_min).numpy()
    right = ma_positions(torch.full((4,), 1.0, dtype=F64), d_off, d_min).numpy()
    np.testing.assert_allclose(left, -d_off + steps, atol=1e-15)
    np.testing.assert_allclose(right, d_off - steps[::-1], atol=1e-15)
    # clamped: far outside [-1, 1] is the same as the bound
    np.testing.assert_allclose(
        ma_positions(t64([-7.0, 9.0, 1.5, -1.2]), d_off, d_min).numpy(),
        ma_positions(t64([-1.0, 1.0, 1.0, -1.0]), d_off, d_min).numpy(),
    )


def test_ma_positions_hand_case():
    # span = 2 * 0.625 - 3 * 0.0625 = 1.0625; a = 0 -> y = -0.625 + 0.53125 = -0.09375 for all
    r = ma_positions(torch.zeros(4, dtype=F64), 0.625, 0.0625).numpy()
    np.testing.assert_allclose(r, -0.09375 + np.arange(4) * 0.0625, atol=1e-15)


def test_ma_positions_order_of_action_does_not_matter_and_batches():
    g = torch.Generator().manual_seed(6)
    act = torch.rand(5, 3, 4, generator=g, dtype=F64) * 2 - 1
    r = ma_positions(act, 0.625, 0.0625)
    assert r.shape == (5, 3, 4)
    torch.testing.assert_close(r, ma_positions(act.flip(-1), 0.625, 0.0625))
    for b in range(5):
        torch.testing.assert_close(r[b, 1], ma_positions(act[b, 1], 0.625, 0.0625))


def test_ma_positions_tight_rail_is_uniform():
    # (M - 1) D_min = 2 D_off: the only feasible layout is the uniform array filling the rail.
    r = ma_positions(t64([0.3, -0.9, 0.1]), 0.1, 0.1).numpy()
    np.testing.assert_allclose(r, [-0.1, 0.0, 0.1], atol=1e-15)


def test_ma_positions_refuses_infeasible_rail():
    with pytest.raises(ValueError, match="d_min"):
        ma_positions(torch.zeros(4, dtype=F64), 0.09, 0.0625)


@pytest.mark.parametrize("dtype", [torch.float32, F64])
def test_ma_positions_dtype_and_gradient(dtype):
    act = torch.tensor([0.2, -0.5, 0.7], dtype=dtype, requires_grad=True)
    r = ma_positions(act, 0.625, 0.0625)
    assert r.dtype == dtype
    r.sum().backward()
    assert act.grad is not None and torch.all(act.grad > 0)


@settings(max_examples=60, deadline=None)
@given(
    roll=st.floats(-math.pi / 3, math.pi / 3),
    pitch=st.floats(-math.pi / 3, math.pi / 3),
    yaw=st.floats(-math.pi, math.pi),
    iota=st.floats(-math.pi, math.pi),
)
def test_level_compensation_is_the_ground_projection_of_R_v(roll, pitch, yaw, iota):
    """The alternative Reading: u' = R v projected on the ground, normalised."""
    R = rotation_matrix(t64(roll), t64(pitch), t64(yaw))
    ax = array_axis(R, iota, mode="level").numpy()
    u = Rotation.from_euler("ZYX", [yaw, pitch, roll]).apply([math.cos(iota), math.sin(iota), 0])
    want = np.array([u[0], u[1], 0.0]) / np.hypot(u[0], u[1])
    np.testing.assert_allclose(ax, want, atol=1e-12)


def test_default_compensation_is_level():
    """model.md §3 (revised 2026-12-15): the default reading is the ground projection of R v."""
    R = rotation_matrix(t64(0.05), t64(-0.04), t64(0.02))
    torch.testing.assert_close(array_axis(R, 0.3), array_axis(R, 0.3, mode="level"))
    assert not torch.allclose(array_axis(R, 0.3), array_axis(R, 0.3, mode="body_normal"))


def test_unknown_compensation_mode_is_refused():
    R = rotation_matrix(t64(0.0), t64(0.0), t64(0.0))
    with pytest.raises(ValueError, match="mode"):
        array_axis(R, 0.0, mode="gimbal")


# ---------------------------------------------------------------------------- aperture reading
def test_aperture_ends_are_the_fixed_array_and_the_full_segment():
    d_off, d_min = 0.625, 0.0625
    a = torch.tensor([-1.0, 1.0, 0.0], dtype=F64)
    r = aperture_positions(a, 4, d_off, d_min)
    torch.testing.assert_close(r[0], fa_positions(4, d_min, dtype=F64))
    torch.testing.assert_close(
        r[1], torch.tensor([-d_off, -d_off / 3, d_off / 3, d_off], dtype=F64)
    )
    d_mid = d_min + 0.5 * (2 * d_off / 3 - d_min)  # a = 0: halfway between the two spacings
    np.testing.assert_allclose(np.diff(r[2].numpy()), d_mid, rtol=1e-12)
    assert aperture_positions(torch.tensor([0.3], dtype=F64), 1, d_off, d_min).tolist() == [[0.0]]


@settings(max_examples=80)
@given(a=st.floats(-5, 5), M=st.integers(1, 12))
def test_aperture_positions_always_meet_17c_and_17d(a, M):
    d_off, d_min = 0.625, 0.0625 * 8 / max(M, 8)  # keep (M - 1) d_min <= 2 d_off
    r = aperture_positions(torch.tensor(a, dtype=F64), M, d_off, d_min).numpy()
    assert r.shape == (M,)
    assert np.all(np.abs(r) <= d_off + 1e-12)
    assert np.all(np.diff(r) >= d_min - 1e-12)
    np.testing.assert_allclose(r.sum(), 0.0, atol=1e-12)  # centred


# ---------------------------------------------------------------------------- inverses of the maps
@settings(max_examples=80)
@given(case=ma_case())
def test_ma_action_inverts_ma_positions(case):
    """ma_positions(ma_action(r)) = r for every feasible layout r (here drawn through
    ma_positions itself, ties and clamped actions included); the action is in [-1, 1]."""
    M, d_off, d_min, action = case
    r = ma_positions(t64(action), d_off, d_min)
    a = ma_action(r, d_off, d_min)
    tol = 1e-9
    assert (a >= -1 - tol).all() and (a <= 1 + tol).all()
    torch.testing.assert_close(ma_positions(a, d_off, d_min), r, atol=1e-12, rtol=0)


def test_ma_action_hand_cases():
    d_off, d_min = 0.625, 0.0625
    # the fixed lambda/2 array is the zero action (it sits in the middle of the rail)
    fa = fa_positions(4, d_min, dtype=F64)
    torch.testing.assert_close(ma_action(fa, d_off, d_min), torch.zeros(4, dtype=F64))
    # packed to the left end: -1 everywhere; an unsorted layout gives the sorted one's action
    left = torch.tensor([-0.625, -0.5625, -0.5, -0.4375], dtype=F64)
    torch.testing.assert_close(ma_action(left, d_off, d_min), torch.full((4,), -1.0, dtype=F64))
    torch.testing.assert_close(ma_action(left.flip(0), d_off, d_min), -torch.ones(4, dtype=F64))
    # a rail with room for one layout only
    assert ma_action(t64([-0.1, 0.0, 0.1]), 0.1, 0.1).tolist() == [0.0, 0.0, 0.0]
    with pytest.raises(ValueError, match="d_min"):
        ma_action(torch.zeros(4, dtype=F64), 0.09, 0.0625)


@pytest.mark.parametrize("M", [1, 2, 4, 8])
def test_aperture_action_inverts_aperture_positions(M):
    d_off, d_min = 0.625, 0.0625
    a = torch.linspace(-1, 1, 9, dtype=F64)
    r = aperture_positions(a, M, d_off, d_min)
    back = aperture_action(r, d_off, d_min)
    if M == 1:
        assert back.tolist() == [-1.0] * 9
    else:
        torch.testing.assert_close(back, a)
        torch.testing.assert_close(aperture_positions(back, M, d_off, d_min), r)
