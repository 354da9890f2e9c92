"""Tests of the action readings (maisac/readings.py): sizes, decodes and heuristic actions."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest
import torch

from maisac.antenna import aperture_positions, fa_positions, ma_positions
from maisac.config import CHOICES, ScenarioConfig
from maisac.env import MAISACEnv
from maisac.readings import (
    READINGS,
    AbsoluteBeams,
    AbsoluteFlight,
    ActionLayout,
    ApertureAntennas,
    EntityPower,
    FixedAntennas,
    PositionAntennas,
    ResidualFlight,
    SlnrBeams,
    SlotPower,
    WmmseBeams,
    slot_beams,
    slot_of,
)

CFG = ScenarioConfig()  # N = 3, M = 4, K_s = 3, K_c = 9, xi = 6
f64 = torch.float64


def test_every_reading_name_of_the_config_has_one_class():
    for field, classes in READINGS.items():
        assert tuple(classes) == CHOICES[field], field
    for field, name in (("beam_action", "slnr"), ("power_action", "entity")):
        lay = ActionLayout.of(CFG.replace(**{field: name}))
        assert type(lay.beams if field == "beam_action" else lay.power) is READINGS[field][name]


ENV_AND_OPTIMISER = ("readings", "scenario", "observation", "env", "optimise", "record")


def test_the_environment_and_the_optimiser_never_compare_reading_names():
    """The environment, the heuristic and the optimiser call the readings; only `READINGS`
    maps the names (config.py validates them)."""
    package = Path(__file__).resolve().parents[1] / "maisac"
    pattern = re.compile(r"(beam|power|antenna|flight)_action\s*(==|!=|\bin\b)")
    hits = [
        f"{p.name}: {line.strip()}"
        for p in (package / f"{m}.py" for m in ENV_AND_OPTIMISER)
        for line in p.read_text(encoding="utf-8").splitlines()
        if pattern.search(line)
    ]
    assert not hits


@pytest.mark.parametrize(
    ("readings", "size"),
    [
        ({}, 21),  # 3 x 3 velocity + 12 entity logits
        ({"power_action": "slot"}, 3 * (3 + 6)),
        ({"beam_action": "absolute", "flight_action": "residual"}, 3 * (3 + 6 * 8) + 12),
        ({"antenna_action": "aperture"}, 3 * 4 + 12),
        ({"antenna_action": "positions"}, 3 * 7 + 12),
        (
            {
                "beam_action": "absolute",
                "flight_action": "residual",
                "power_action": "slot",
                "antenna_action": "positions",
            },
            183,
        ),
    ],
)
def test_sizes(readings, size):
    lay = ActionLayout.of(CFG.replace(**readings))
    assert lay.size == size
    assert MAISACEnv(**readings).action_space.shape == (size,)


def test_beam_readings_sizes_and_decodes():
    assert SlnrBeams(CFG).per_slot == 0 and AbsoluteBeams(CFG).per_slot == 8
    slots = torch.rand(2, 3, 6, 8, dtype=f64)
    assert SlnrBeams(CFG).split(slots) is None and SlnrBeams(CFG).join(None) == []
    beams = AbsoluteBeams(CFG).split(slots)
    torch.testing.assert_close(beams, torch.complex(slots[..., :4], slots[..., 4:]))
    torch.testing.assert_close(torch.cat(AbsoluteBeams(CFG).join(beams), dim=-1), slots)
    # the absolute decode: slot i of UAV n is its i-th entity's beam, normalised; a target's beam
    # is its transmitter's
    cfg = CFG
    alpha = torch.zeros(1, 3, 12, dtype=f64)
    alpha[0, torch.tensor([0, 1, 2] * 4), torch.arange(12)] = 1.0
    tx = torch.tensor([[0, 1, 2]])
    h = torch.zeros(1, 3, 9, 4, dtype=torch.complex128)
    power = torch.rand(1, 3, 12, dtype=f64)
    w_u, w_t, p = AbsoluteBeams(cfg).decode(beams[:1], alpha, tx, h, scene=None, power=power)
    assert w_u.shape == (1, 3, 9, 4) and w_t.shape == (1, 3, 4)
    assert p is power  # the power reading's watts, unchanged
    unit = lambda v: v / torch.linalg.vector_norm(v)  # noqa: E731
    for k in range(3):  # target k is UAV k's first entity: slot 0
        torch.testing.assert_close(w_t[0, k], unit(beams[0, k, 0]))
    # user 0 (entity 3) is UAV 0's second entity: slot 1
    torch.testing.assert_close(w_u[0, 0, 0], unit(beams[0, 0, 1]))


def _slot_inputs(cfg: ScenarioConfig, seed: int = 0):
    """A slot of the environment: its physics' inputs to `BeamReading.decode`."""
    env = MAISACEnv(cfg.replace(episode_slots=4))
    env.reset(seed=seed)
    env.step(env.heuristic_action())
    core = env.core
    st, ph = core.state, core.physics
    a_u, a_t = ph.steering(st, st.r)
    h = ph.user_channels(st, st.r, a_u)
    geom = st.geometry()
    from maisac.sensing import bistatic_scene

    scene = bistatic_scene(a_t, a_u, st.uav_pos, st.target_pos, st.user_pos, geom.tx, geom.rx)
    return st.alpha, geom.tx, h, scene


def test_wmmse_beams_reading_keeps_the_targets_watts_and_each_uavs_budget():
    """'wmmse': the targets' beams and watts are 'slnr''s; each UAV's users share out exactly
    what the power reading gave them, with WMMSE's beams from the weights of their shares (1 at
    the equal split: `channel.wmmse_beams` with unit weights); with 0 iterations it is 'slnr'."""
    from maisac.channel import wmmse_beams

    cfg = ScenarioConfig()
    alpha, tx, h, scene = _slot_inputs(cfg)
    Ks = cfg.k_targets
    logits = torch.linspace(-1, 1, 12, dtype=f64)[None]
    p = EntityPower(cfg).watts(logits, alpha)
    w_s, wt_s, p_s = SlnrBeams(cfg).decode(None, alpha, tx, h, scene, p)
    w_w, wt_w, p_w = WmmseBeams(cfg).decode(None, alpha, tx, h, scene, p)
    torch.testing.assert_close(wt_w, wt_s, rtol=0, atol=0)
    torch.testing.assert_close(p_w[..., :Ks], p[..., :Ks], rtol=0, atol=0)
    torch.testing.assert_close(p_w.sum(-1), p.sum(-1), rtol=1e-12, atol=0)  # P_max each
    assert (p_w[alpha == 0] == 0).all()
    assert not torch.allclose(w_w, w_s)  # the iterations moved the users' beams
    zero = WmmseBeams(cfg.replace(wmmse_iters=0)).decode(None, alpha, tx, h, scene, p)
    for a, b in zip(zero, (w_s, wt_s, p_s), strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
    # the equal split: unit weights
    p_eq = EntityPower(cfg).watts(torch.zeros(1, 12, dtype=f64), alpha)
    w_e, _, p_e = WmmseBeams(cfg).decode(None, alpha, tx, h, scene, p_eq)
    a_u = alpha[..., Ks:]
    v0 = SlnrBeams(cfg).decode(None, alpha, tx, h, scene, p_eq)[0] * p_eq[..., Ks:, None].sqrt()
    w_ref, p_ref = wmmse_beams(
        h,
        v0,
        a_u,
        p_eq[..., Ks:].sum(-1) * 1.0,
        torch.ones(1, 9, dtype=f64),
        cfg.noise_w,
        cfg.wmmse_iters,
    )
    torch.testing.assert_close(p_e[..., Ks:], p_ref, rtol=1e-12, atol=0)
    live = p_ref > 0  # a pair the iterations dropped keeps its SLNR beam, at no power
    torch.testing.assert_close(w_e[live], w_ref[live], rtol=1e-10, atol=1e-12)
    torch.testing.assert_close(w_e[~live], w_s[~live], rtol=0, atol=0)


def test_wmmse_reading_outscores_slnr_on_the_heuristics_slots():
    """What the default reading is for (model.md §10): on the heuristic's own slots, WMMSE's
    sum of log2(1 + SINR) is far above the SLNR beams' at the same split."""
    from maisac.scenario import SlotPhysics

    gains = []
    for seed in range(3):
        cfg = ScenarioConfig()
        env = MAISACEnv(cfg.replace(episode_slots=4))
        env.reset(seed=seed)
        st = env.core.state
        zero = torch.zeros(1, 12, dtype=f64)
        se = {}
        for name in ("wmmse", "slnr"):
            ph = SlotPhysics(cfg.replace(beam_action=name))
            out = ph.evaluate(st, st.r, None, zero)
            se[name] = ph.objective(out.user_sinr, out.sensing_sinr)[0].item()
        gains.append(se["wmmse"] / se["slnr"])
    assert min(gains) > 1.5


def test_beam_heuristics():
    calls = []
    mr = torch.ones(1, 3, 6, 4, dtype=torch.complex128)
    assert SlnrBeams(CFG).heuristic(lambda: calls.append(1) or mr) is None
    assert not calls  # SLNR needs no maximum-ratio beams
    assert AbsoluteBeams(CFG).heuristic(lambda: mr) is mr


def test_power_readings_sizes_decodes_and_zero():
    ent, slot = EntityPower(CFG), SlotPower(CFG)
    assert (ent.per_slot, ent.at_end, ent.shape) == (0, 12, (12,))
    assert (slot.per_slot, slot.at_end, slot.shape) == (1, 0, (3, 6))
    alpha = torch.zeros(1, 3, 12, dtype=f64)
    alpha[0, torch.tensor([0, 1, 2] * 4), torch.arange(12)] = 1.0
    logits = torch.linspace(-1, 1, 12, dtype=f64)[None]
    p = ent.watts(logits, alpha)
    for n in range(3):
        served = alpha[0, n].bool()
        want = CFG.p_max_w * torch.softmax(logits[0, served], dim=0)
        torch.testing.assert_close(p[0, n, served], want)
        assert (p[0, n, ~served] == 0).all()
    # per slot: UAV n's i-th entity takes slot i's logit
    slot_logits = torch.arange(18, dtype=f64).reshape(1, 3, 6) / 18
    pairs = slot.per_pair(slot_logits, alpha)
    for n in range(3):
        for i, e in enumerate(torch.nonzero(alpha[0, n]).flatten().tolist()):
            assert pairs[0, n, e] == slot_logits[0, n, i]
    for reading in (ent, slot):
        zero = reading.zero(2, f64)
        assert zero.shape == (2, *reading.shape) and (zero == 0).all()
        p = reading.watts(zero, alpha.expand(2, -1, -1))  # the equal split
        torch.testing.assert_close(p.sum(-1), torch.full((2, 3), CFG.p_max_w, dtype=f64))


def test_antenna_readings_sizes_decodes_and_heuristic():
    cfg = CFG.replace(scheme="scheme1")
    fa = fa_positions(4, cfg.d_min_m, dtype=f64)
    held = fa.expand(2, 3, 4).clone()
    ant = torch.rand(2, 3, 4, dtype=f64) * 2 - 1
    fixed, pos, ap = FixedAntennas(cfg), PositionAntennas(cfg), ApertureAntennas(cfg)
    assert (fixed.per_uav, pos.per_uav, ap.per_uav) == (0, 4, 1)
    assert (fixed.searches_layout, pos.searches_layout, ap.searches_layout) == (False, True, True)
    torch.testing.assert_close(fixed.positions(ant[..., :0], held), held)
    torch.testing.assert_close(pos.positions(ant, held), ma_positions(ant, 0.625, 0.0625))
    want = aperture_positions(ant[..., 0], 4, 0.625, 0.0625)
    torch.testing.assert_close(ap.positions(ant[..., :1], held), want)
    # fixed arrays (an FA scheme) hold their layout whatever the entries
    fa_scheme = PositionAntennas(CFG.replace(scheme="scheme2"))
    assert not fa_scheme.searches_layout
    torch.testing.assert_close(fa_scheme.positions(ant, held), held)
    # the heuristic's entries are the fixed layout, and encode inverts positions
    for reading in (fixed, pos, ap):
        h = reading.heuristic(fa, 2)
        assert h.shape == (2, 3, reading.per_uav)
        torch.testing.assert_close(reading.positions(h, held), fa.expand(2, 3, 4))
        r = reading.positions(ant[..., : reading.per_uav], held)
        if reading.per_uav:
            torch.testing.assert_close(reading.positions(reading.encode(r), held), r)


def test_flight_readings_commands_and_heuristic():
    h = torch.full((2, 3, 3), 0.5, dtype=f64)
    a = torch.rand(2, 3, 3, dtype=f64)
    torch.testing.assert_close(AbsoluteFlight(CFG).command(a, lambda: h), a)
    res = ResidualFlight(CFG.replace(flight_residual_scale=0.25))
    torch.testing.assert_close(res.command(a, lambda: h), h + 0.25 * a)
    assert AbsoluteFlight(CFG).heuristic(lambda: h, 2, f64) is h
    zero = res.heuristic(lambda: h, 2, f64)
    assert zero.shape == (2, 3, 3) and (zero == 0).all()
    torch.testing.assert_close(res.command(zero, lambda: h), h)  # zero flies the heuristic


def test_slot_of_and_slot_beams():
    alpha = torch.tensor([[[1.0, 0.0, 1.0, 1.0], [0.0, 1.0, 0.0, 0.0]]])
    assert slot_of(alpha).tolist() == [[[0, 0, 1, 2], [0, 0, 0, 0]]]
    ent = torch.arange(8, dtype=f64).reshape(1, 2, 4, 1).to(torch.complex128)
    got = slot_beams(ent, alpha, 3)[..., 0].real
    assert got.tolist() == [[[0.0, 2.0, 3.0], [5.0, 0.0, 0.0]]]


def test_the_heuristic_action_is_the_readings_own():
    env = MAISACEnv(beam_action="absolute", antenna_action="aperture", flight_action="absolute")
    env.reset(seed=0)
    core = env.core
    parts = core.layout.split(torch.as_tensor(env.heuristic_action(), dtype=f64)[None])
    assert (parts.antennas == -1).all() and (parts.logits == 0).all()
    torch.testing.assert_close(parts.velocity, core.heuristic_velocity().float().double())
    mr = core.physics.mr_slot_beams(core.state, core.fa_r.expand(1, 3, 4))
    torch.testing.assert_close(parts.beams, mr.to(torch.complex64).to(torch.complex128))
    assert abs(parts.beams[0, 0, 0]).square().sum().item() == pytest.approx(1.0, rel=1e-6)
    assert math.isclose(float(abs(parts.beams[0, 0, 0, 0])), 0.5, rel_tol=1e-6)


def test_candidate_layouts_start_at_the_fixed_array_and_keep_17c_17d():
    from maisac.readings import CandidateAntennas

    cfg = ScenarioConfig(antenna_action="candidates", n_antennas=6, antenna_candidates=9)
    fam = CandidateAntennas(cfg).candidates(f64)
    assert fam.shape == (9, 6)
    torch.testing.assert_close(fam[0], fa_positions(6, cfg.d_min_m, dtype=f64))
    assert (fam.abs() <= cfg.d_off_m + 1e-12).all()  # (17c)
    assert (fam.diff(dim=-1) >= cfg.d_min_m - 1e-12).all()  # (17d)
    assert fam[-1, -1].item() == pytest.approx(cfg.d_off_m)  # the whole segment


def test_candidate_layouts_climb_the_score_uav_by_uav():
    """Coordinate ascent on a score with a known best: each UAV's spacing is chosen with the
    others held, so one sweep after the common spacing finds a separable score's best spacing
    for every UAV; without a score (the slot model) and on FA schemes the held layout stays."""
    from maisac.readings import CandidateAntennas

    cfg = ScenarioConfig(antenna_action="candidates", antenna_sweeps=1)
    reading = CandidateAntennas(cfg)
    fam = reading.candidates(f64)
    want = torch.tensor([[3, 11, 7], [0, 15, 5]])  # the best candidate of each copy's UAVs
    target = fam[want]  # [B, N, M]

    def score(r):  # [B, C, N, M] -> [B, C]: separable over UAVs
        return -(r - target[:, None]).abs().sum((-1, -2))

    held = torch.zeros(2, 3, 4, dtype=f64)
    ant = torch.zeros(2, 3, 0, dtype=f64)
    torch.testing.assert_close(reading.positions(ant, held, score), target)
    torch.testing.assert_close(reading.positions(ant, held), held)  # no score: kept
    # no pass UAV by UAV: the best common spacing (the score's sum over UAVs is separable: the
    # common spacing nearest all three targets)
    common = CandidateAntennas(cfg.replace(antenna_sweeps=0)).positions(ant, held, score)
    assert (common == common[:, :1]).all()
    best = torch.stack([score(fam[None, :, None].expand(2, 16, 3, 4))]).squeeze(0).argmax(-1)
    torch.testing.assert_close(common[:, 0], fam[best])
    fa = CandidateAntennas(cfg.replace(scheme="scheme2"))
    torch.testing.assert_close(fa.positions(ant, held, score), held)  # FA: the fixed array


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_candidate_layouts_never_score_below_the_fixed_array(seed):
    """On the environment's slots, the chosen layout's objective at the equal split (the score)
    is at least the lambda/2 array's (MA >= FA on that objective), and the step uses it."""
    env = MAISACEnv(ScenarioConfig(antenna_action="candidates", episode_slots=5))
    env.reset(seed=seed)
    core = env.core
    for _ in range(3):
        st, ph = core.state, core.physics
        ant = torch.zeros(1, 3, 0, dtype=f64)
        r = ph.antenna_positions(st, ant)
        fa = core.fa_r.expand(1, 3, 4)
        both = ph.layout_score(st, torch.stack([r, fa], dim=1))  # [1, 2]
        assert both[0, 0] >= both[0, 1]
        info = env.step(env.heuristic_action())[4]
        torch.testing.assert_close(torch.as_tensor(info["antenna_positions"]), r[0])


def test_the_layout_score_with_fewer_iterations_is_that_readings_objective():
    """``antenna_score_iters=k`` scores the candidates by the objective of the 'wmmse' reading
    with k iterations (0: the SLNR beams), and the slot then plays its own reading's beams;
    None scores with the slot's own beams."""
    env = MAISACEnv(ScenarioConfig(episode_slots=5))
    env.reset(seed=2)
    st = env.core.state
    fam = env.core.layout.antennas.candidates(f64)
    cands = fam[None, :, None].expand(1, fam.shape[0], 3, fam.shape[1])
    base = ScenarioConfig()
    from maisac.scenario import SlotPhysics

    own = SlotPhysics(base).layout_score(st, cands)
    for k in (0, 1, 5):
        cheap = SlotPhysics(base.replace(antenna_score_iters=k)).layout_score(st, cands)
        ref = SlotPhysics(base.replace(wmmse_iters=k)).layout_score(st, cands)
        torch.testing.assert_close(cheap, ref, rtol=0, atol=0)
    torch.testing.assert_close(SlotPhysics(base.replace(antenna_score_iters=5)).layout_score(
        st, cands), own, rtol=0, atol=0)  # fmt: skip
    assert not torch.allclose(SlotPhysics(base.replace(antenna_score_iters=0)).layout_score(
        st, cands), own)  # fmt: skip
