"""Rerun recordings (maisac.record): write short episodes, read them back with rerun's reader.

The reader is ``rerun.chunk.RrdReader`` (rerun-sdk >= 0.41): every chunk of the file's recording
store, with its entity path and its rows on the ``slot`` timeline.
"""

from collections import defaultdict

import gymnasium as gym
import numpy as np
import pytest
import rerun as rr
import torch
from helpers import flight_for
from rerun.chunk import RrdReader

from maisac.config import lin_to_db
from maisac.env import ENV_ID, MAISACEnv, MAISACVectorEnv
from maisac.record import DB_FLOOR, record_episode

SLOTS = 5
SEED = 3


def read_rrd(path) -> tuple[set[str], dict[str, dict[int, dict]]]:
    """All entity paths of the file's recording, and each temporal entity's components by slot.

    Returns (paths, series): series[entity][slot][component] is that row's value, e.g.
    series["/metrics/sum_rate_mbps"][0]["Scalars:scalars"] == [rate]; static rows are only
    counted in paths.
    """
    reader = RrdReader(path)
    assert len(reader.recordings()) == 1
    paths: set[str] = set()
    series: dict[str, dict[int, dict]] = defaultdict(dict)
    for chunk in reader.stream().to_chunks():
        paths.add(chunk.entity_path)
        if chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        cols = [n for n in batch.schema.names if ":" in n]  # component columns
        for i, t in enumerate(batch.column("slot").to_pylist()):
            series[chunk.entity_path][t] = {c: batch.column(c)[i].as_py() for c in cols}
    return paths, series


def scalar(series, entity) -> np.ndarray:
    """The values of a Scalars entity at slots 0, 1, ... as an array."""
    rows = series[entity]
    return np.array([rows[t]["Scalars:scalars"][0] for t in sorted(rows)])


@pytest.fixture(scope="module")
def heuristic_recording(tmp_path_factory):
    cfg = dict(episode_slots=12)
    path = tmp_path_factory.mktemp("rec") / "sub" / "heuristic.rrd"  # parent made on demand
    summary = record_episode(MAISACEnv(**cfg), "heuristic", path, seed=SEED, max_slots=SLOTS)
    # The same episode, stepped directly, for the values the recording should hold.
    env = MAISACEnv(**cfg)
    env.reset(seed=SEED)
    infos = [env.step(env.heuristic_action())[4] for _ in range(SLOTS)]
    return path, summary, infos, env.config


def test_entities_and_slots(heuristic_recording):
    path, summary, _, cfg = heuristic_recording
    paths, series = read_rrd(path)
    N, M, Kc, Ks = cfg.n_uav, cfg.n_antennas, cfg.k_users, cfg.k_targets
    scene = [
        "/world/uavs",
        "/world/trails",
        "/world/users",
        "/world/targets",
        "/world/centroids",
        "/world/array_axis",
        "/world/beams",
        "/world/bistatic",
    ]
    series_paths = [
        "/metrics/sum_rate_mbps",
        "/reward/reward",
        "/reward/spectral_efficiency",
        "/penalties/sensing",
        "/penalties/collisions",
        "/sinr/targets/threshold",
        *[f"/sinr/users/u{k}" for k in range(Kc)],
        *[f"/beam_gain/users/u{k}" for k in range(Kc)],
        *[f"/sinr/targets/t{k}" for k in range(Ks)],
        *[f"/beam_gain/targets/t{k}" for k in range(Ks)],
        *[f"/antennas/uav{n}/m{m}" for n in range(N) for m in range(M)],
    ]
    assert {"/world", "/world/flight_box", "/config"} <= paths  # static
    for entity in scene + series_paths:
        assert entity in paths, entity
        assert sorted(series[entity]) == list(range(SLOTS)), entity
    assert summary["slots"] == SLOTS
    assert RrdReader(path).blueprints(), "default blueprint missing"


def test_values_match_the_episode(heuristic_recording):
    path, summary, infos, cfg = heuristic_recording
    _, series = read_rrd(path)
    rate = np.array([i["sum_rate_mbps"] for i in infos])
    np.testing.assert_allclose(scalar(series, "/metrics/sum_rate_mbps"), rate)
    assert summary["mean_sum_rate_mbps"] == pytest.approx(rate.mean())
    ok = np.array([i["sensing_ok"] for i in infos])
    assert summary["sensing_satisfaction"] == pytest.approx(ok.mean())
    for k in range(cfg.k_users):
        want = np.maximum(lin_to_db(np.array([i["user_sinr"][k] for i in infos])), DB_FLOOR)
        np.testing.assert_allclose(scalar(series, f"/sinr/users/u{k}"), want)
    for k in range(cfg.k_targets):
        want = np.maximum(lin_to_db(np.array([i["sensing_sinr"][k] for i in infos])), DB_FLOOR)
        np.testing.assert_allclose(scalar(series, f"/sinr/targets/t{k}"), want)
        # The default 'slnr' reading's target beam gives up array gain toward the target to
        # suppress clutter: G/M <= 1 (0 dB), and < 1 where there is clutter to avoid.
        assert np.all(scalar(series, f"/beam_gain/targets/t{k}") <= 1e-9)
    np.testing.assert_allclose(scalar(series, "/sinr/targets/threshold"), cfg.gamma_thr_db)
    r = np.array([i["antenna_positions"] for i in infos])  # [T, N, M]
    np.testing.assert_allclose(scalar(series, "/antennas/uav1/m0"), r[:, 1, 0])
    # The scene: each trail grows one point per slot, one strip per UAV, labelled UAVs.
    trails = series["/world/trails"]
    for t in range(SLOTS):
        strips = trails[t]["LineStrips3D:strips"]
        assert [len(s) for s in strips] == [t + 1] * cfg.n_uav
    assert series["/world/uavs"][0]["Points3D:labels"] == [f"UAV {n}" for n in range(cfg.n_uav)]
    assert len(series["/world/users"][SLOTS - 1]["Points3D:positions"]) == cfg.k_users


def test_heuristic_target_beam_is_maximum_ratio_under_absolute_beams(tmp_path):
    # The heuristic's beams are maximum ratio on the fixed layout: gain G/M = 1 (0 dB).
    cfg = dict(
        episode_slots=4, k_users=5, k_targets=2, beam_action="absolute", flight_action="residual"
    )
    path = tmp_path / "heuristic.rrd"
    record_episode(MAISACEnv(**cfg), "heuristic", path, seed=SEED)
    _, series = read_rrd(path)
    for k in range(2):
        np.testing.assert_allclose(scalar(series, f"/beam_gain/targets/t{k}"), 0.0, atol=1e-6)
        np.testing.assert_allclose(scalar(series, f"/beam_gain/users/u{k}"), 0.0, atol=1e-6)


@pytest.mark.parametrize("beam_action", ["slnr", "absolute"])
def test_beam_gains_match_core_evaluate(tmp_path, beam_action):
    # Random beams and antenna positions: the logged gain |a^H w|^2 / M of each entity's beam
    # equals the one built from SlotPhysics.evaluate's beams and steering on the slot's state.
    cfg = dict(
        episode_slots=4,
        k_users=5,
        k_targets=2,
        beam_action=beam_action,
        antenna_action="positions",
        flight_action=flight_for(beam_action),
    )
    path = tmp_path / "random.rrd"
    record_episode(MAISACEnv(**cfg), "random", path, seed=SEED)
    _, series = read_rrd(path)
    env = MAISACEnv(**cfg)
    env.reset(seed=SEED)
    env.action_space.seed(SEED)
    core, c = env.core, env.config
    for t in range(c.episode_slots):
        action = env.action_space.sample()
        _, ant, beams, logits = core.layout.split(torch.as_tensor(action[None], dtype=core.dtype))
        state, physics = core.state, core.physics
        r = physics.antenna_positions(state, ant)
        w = physics.evaluate(state, r, beams, logits).beams[0]  # [N, E, M]
        a_u, a_t = physics.steering(state, r)
        a = torch.cat([a_t, a_u], dim=-2)[0]
        alpha = torch.cat([state.assoc.alpha_targets, state.assoc.alpha_users], dim=-1)[0]
        g = ((a.conj() * w).sum(-1).abs().square() * alpha).sum(0) / c.n_antennas  # [E]
        want = np.maximum(lin_to_db(g.numpy()), DB_FLOOR)
        got = [series[f"/beam_gain/targets/t{k}"][t]["Scalars:scalars"][0] for k in range(2)]
        got += [series[f"/beam_gain/users/u{k}"][t]["Scalars:scalars"][0] for k in range(5)]
        np.testing.assert_allclose(got, want, atol=1e-9)
        assert np.all(g.numpy() <= 1 + 1e-12)  # |a^H w|^2 <= |a|^2 |w|^2 = M
        env.step(action)


def test_truncation_random_policy_and_wrapper(tmp_path):
    # Episode shorter than max_slots, random policy, env made by gym.make (wrapped).
    env = gym.make(ENV_ID, episode_slots=3, k_users=4, k_targets=2)
    path = tmp_path / "random.rrd"
    summary = record_episode(env, "random", path, seed=0, max_slots=10)
    assert summary["slots"] == 3
    _, series = read_rrd(path)
    assert sorted(series["/world/uavs"]) == [0, 1, 2]
    assert sorted(series["/sinr/users/u3"]) == [0, 1, 2]
    assert rr.get_global_data_recording() is None  # its own RecordingStream, not the global one


def test_callable_policy(tmp_path):
    env = MAISACEnv(episode_slots=2, k_users=3, k_targets=1)
    zero = np.zeros(env.action_space.shape, dtype=np.float32)
    summary = record_episode(env, lambda obs: zero, tmp_path / "zero.rrd", seed=1)
    assert summary["slots"] == 2
    assert np.isfinite(summary["mean_sum_rate_mbps"])


def test_a_flight_callable_flies_the_uavs_and_the_recording_shows_it(tmp_path):
    """``flight``: the UAVs go where it says (here: a planner's flight, checked against the
    same planner stepping the environment directly), and the scene logs those positions."""
    from maisac.planner import FlightPlanner, PlannerSettings

    cfg = dict(episode_slots=4, antenna_action="fixed")

    def planned():
        planner = FlightPlanner(PlannerSettings(horizon=2, population=8, iterations=2, elites=2))

        def flight(core):
            if core.t == 0:
                planner.reset(core, [SEED])
            return planner.plan(core)

        return flight

    path = tmp_path / "planned.rrd"
    summary = record_episode(MAISACEnv(**cfg), "heuristic", path, seed=SEED, flight=planned())
    env = MAISACEnv(**cfg)
    env.reset(seed=SEED)
    flight, uavs = planned(), []
    for _ in range(4):
        uavs.append(env.core.state.uav_pos[0].numpy().copy())
        env.step(env.heuristic_action(), uav_next=flight(env.core)[0])
    _, series = read_rrd(path)
    for t in range(4):
        got = np.array(series["/world/uavs"][t]["Points3D:positions"])
        np.testing.assert_allclose(got, uavs[t], rtol=1e-6)
    assert summary["slots"] == 4
    heur, path_h = MAISACEnv(**cfg), []
    heur.reset(seed=SEED)
    for _ in range(4):
        path_h.append(heur.core.state.uav_pos[0].numpy().copy())
        heur.step(heur.heuristic_action())
    assert not np.allclose(path_h, uavs)  # not the heuristic's flight


@pytest.mark.parametrize(
    ("policy", "path", "match"),
    [
        ("greedy", "ok.rrd", "policy"),
        (42, "ok.rrd", "policy"),
        ("heuristic", "out.txt", "'.rrd'"),
        ("heuristic", "", "'.rrd'"),
        ("heuristic", "is_a_dir.rrd", "directory"),
        ("heuristic", "a_file/x.rrd", "folder"),
        ("heuristic", 7, "path"),
    ],
)
def test_bad_arguments_raise(tmp_path, policy, path, match):
    (tmp_path / "is_a_dir.rrd").mkdir()
    (tmp_path / "a_file").write_text("")
    env = MAISACEnv(episode_slots=2)
    full = tmp_path / path if isinstance(path, str) else path
    with pytest.raises(ValueError, match=match):
        record_episode(env, policy, full)
    assert not (tmp_path / "ok.rrd").exists()  # nothing written before the check


def test_bad_env_and_slots_raise(tmp_path):
    with pytest.raises(ValueError, match="single MAISACEnv"):
        record_episode(MAISACVectorEnv(2), "heuristic", tmp_path / "v.rrd")
    with pytest.raises(ValueError, match="max_slots"):
        record_episode(MAISACEnv(), "heuristic", tmp_path / "m.rrd", max_slots=0)
    env = MAISACEnv(episode_slots=2)
    with pytest.raises(ValueError, match="NaN"):  # the env's own action check passes through
        record_episode(env, lambda obs: np.full(env.action_space.shape, np.nan), tmp_path / "n.rrd")


def test_a_recording_that_cannot_be_written_or_fails_leaves_nothing(tmp_path):
    """Issue 13: a folder that cannot be written is a ValueError before anything is written; a
    policy of the wrong shape is named, and the episode, written to a temporary file renamed at
    the end, leaves no partial .rrd and an earlier file as it was."""
    env = MAISACEnv(episode_slots=3)
    with pytest.raises(ValueError, match="path: cannot"):
        record_episode(env, "heuristic", "/proc/maisac-test.rrd")
    path = tmp_path / "ep.rrd"
    path.write_bytes(b"an earlier recording")
    with pytest.raises(ValueError, match=r"policy: returned an action of shape \(2,\)"):
        record_episode(env, lambda obs: np.zeros(2, np.float32), path, seed=0)
    assert path.read_bytes() == b"an earlier recording"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ep.rrd"]  # no partial temporary file
    record_episode(env, "heuristic", path, seed=0)
    assert path.stat().st_size > 1000
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ep.rrd"]
