"""Tests of maisac.assoc: Algorithm 1 (HDBSCAN, Hungarian, secondary coverage, guidance) and the
nearest-UAV association (model.md §6)."""

from __future__ import annotations

import itertools
import math
import warnings

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from sklearn.cluster import HDBSCAN

import maisac.assoc as assoc
from maisac.assoc import (
    AssocResult,
    HDBSCANAssociator,
    NearestAssociator,
    assign_clusters,
    closest_pair_first,
    cluster_centroids,
    cluster_users,
    guidance_forces,
    make_associator,
)
from maisac.config import ScenarioConfig

AREA = 500.0


# ---------------------------------------------------------------------------- helpers
def make_cfg(n_uav=3, k_users=9, k_targets=3, max_load=None, **kw) -> ScenarioConfig:
    return ScenarioConfig(
        n_uav=n_uav, k_users=k_users, k_targets=k_targets, max_load=max_load, **kw
    )


def ground(xy) -> torch.Tensor:
    """[..., K, 2] (x, y) -> [..., K, 3] float64 positions at z = 0."""
    xy = torch.as_tensor(np.asarray(xy, dtype=np.float64))
    return torch.cat([xy, torch.zeros_like(xy[..., :1])], dim=-1)


def air(xyz) -> torch.Tensor:
    return torch.as_tensor(np.asarray(xyz, dtype=np.float64))


def user_layout(rng: np.random.Generator, kind: str, k: int) -> np.ndarray:
    """[k, 2] user (x, y) of one kind of layout."""
    if kind == "uniform":
        return rng.uniform(0, AREA, (k, 2))
    if kind == "hotspots":
        centres = rng.uniform(0, AREA, (3, 2))
        return np.clip(centres[rng.integers(0, 3, k)] + rng.normal(0, 20, (k, 2)), 0, AREA)
    if kind == "one_point":
        return np.tile(rng.uniform(0, AREA, (1, 2)), (k, 1))
    if kind == "chain":  # on a line, each gap 1.5 times the previous: HDBSCAN finds only noise
        x = np.cumsum(np.r_[0.0, 1.5 ** np.arange(k - 1)])[:k]
        x = x / max(x[-1:].sum(), 1.0) * AREA
        return np.stack([x, np.full(k, rng.uniform(0, AREA))], axis=-1)
    raise ValueError(kind)


def random_batch(rng, n_env, n_uav, k_users, k_targets, kind="uniform"):
    """(uav_pos [B, N, 3], user_pos [B, K_c, 3], target_pos [B, K_s, 3]), float64."""
    uav = np.concatenate(
        [rng.uniform(0, AREA, (n_env, n_uav, 2)), rng.uniform(80, 120, (n_env, n_uav, 1))], -1
    )
    users = np.stack([user_layout(rng, kind, k_users) for _ in range(n_env)])
    targets = rng.uniform(0, AREA, (n_env, k_targets, 2))
    return air(uav), ground(users), ground(targets)


def check_valid(res: AssocResult, n_env, n_uav, k_users, k_targets, xi) -> None:
    """(17j) exactly one UAV per user and target, loads <= xi, and consistent fields."""
    assert res.alpha_users.shape == (n_env, n_uav, k_users)
    assert res.alpha_targets.shape == (n_env, n_uav, k_targets)
    for alpha, serving in (
        (res.alpha_users, res.serving_user),
        (res.alpha_targets, res.serving_target),
    ):
        assert serving.dtype == torch.long
        assert torch.all(alpha.sum(dim=1) == 1)
        assert torch.all((alpha == 0) | (alpha == 1))
        assert torch.equal(alpha.argmax(dim=1), serving)
        assert torch.all((serving >= 0) & (serving < n_uav))
    load = res.alpha_users.sum(dim=-1) + res.alpha_targets.sum(dim=-1)
    assert torch.all(load <= xi)
    assert res.guidance.shape == (n_env, n_uav, 3)
    assert torch.all(res.guidance[..., 2] == 0)
    assert torch.isfinite(res.guidance).all()


def check_clustering(res: AssocResult, b: int, uav: torch.Tensor, users: torch.Tensor) -> None:
    """The clustering fields of env ``b`` against Algorithm 1 lines 4-10 applied by hand."""
    xy = users[b, :, :2].numpy()
    labels = res.user_labels[b].numpy()
    mu = cluster_centroids(xy, labels)
    uav_cluster = assign_clusters(uav[b].numpy(), mu)
    assert res.uav_cluster[b].tolist() == uav_cluster.tolist()
    for n, u in enumerate(uav_cluster.tolist()):
        if u < 0:
            assert torch.isnan(res.centroid_of_uav[b, n]).all()
            assert res.cluster_load[b, n] == 0 and not res.shared[b, n]
            continue
        np.testing.assert_allclose(res.centroid_of_uav[b, n].numpy(), [*mu[u], 0.0])
        assert res.cluster_load[b, n] == int((labels == u).sum())
        assert bool(res.shared[b, n]) == (int((uav_cluster == u).sum()) > 1)


def reference_fill(dist: np.ndarray, allowed: np.ndarray, load: list, xi: int) -> list:
    """Closest pair first, as a plain loop over the pairs sorted by (distance, entity, UAV)."""
    n_ent, n_uav = dist.shape
    serving = [-1] * n_ent
    pairs = sorted((dist[k, n], k, n) for k in range(n_ent) for n in range(n_uav))
    for _, k, n in pairs:
        if serving[k] < 0 and allowed[k, n] and load[n] < xi:
            serving[k] = n
            load[n] += 1
    return serving


def np_sq_dist(uav: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """[K, N] squared distances (they order as the distances do), computed with the module's
    arithmetic so that exact ties, as in the one-point layout, stay ties."""
    d = pts[:, None, :] - uav[None, :, :]
    return d[..., 0] ** 2 + d[..., 1] ** 2 + d[..., 2] ** 2


def reference_assoc(uav, users, targets, labels, uav_cluster, xi, serving_target=None):
    """model.md §6 per-slot association of one environment, as plain loops.

    Returns (users, targets).

    ``serving_target`` given: targets are kept (HDBSCAN between clusterings); else re-decided.
    With ``labels`` all -1 this is the nearest-UAV association.
    """
    n_uav, k_users = uav.shape[0], users.shape[0]
    if serving_target is None:
        anyone = np.ones((targets.shape[0], n_uav), dtype=bool)
        serving_target = reference_fill(np_sq_dist(uav, targets), anyone, [0] * n_uav, xi)
    load = [sum(1 for n in serving_target if n == m) for m in range(n_uav)]
    d = np_sq_dist(uav, users)
    member = np.array(
        [
            [labels[k] >= 0 and uav_cluster[n] == labels[k] for n in range(n_uav)]
            for k in range(k_users)
        ]
    ).reshape(k_users, n_uav)
    first = reference_fill(d, member, load, xi)
    left = np.array([[first[k] < 0] * n_uav for k in range(k_users)]).reshape(k_users, n_uav)
    second = reference_fill(d, left, load, xi)
    return [f if f >= 0 else s for f, s in zip(first, second, strict=True)], list(serving_target)


# ---------------------------------------------------------------------------- invariants (17j)
@settings(max_examples=50, deadline=None)
@given(
    n_uav=st.integers(2, 6),
    k_users=st.integers(0, 60),
    k_targets=st.integers(0, 5),
    kind=st.sampled_from(["uniform", "hotspots", "one_point", "chain"]),
    tight=st.booleans(),
    seed=st.integers(0, 2**32 - 1),
)
def test_every_entity_has_one_uav_and_no_uav_exceeds_xi(
    n_uav, k_users, k_targets, kind, tight, seed
):
    """Any layout and size: one UAV per entity, loads <= xi, and the model.md §6 rules."""
    k_all = k_users + k_targets
    max_load = max(1, math.ceil(k_all / n_uav)) if tight else None  # tight: caps bind
    cfg = make_cfg(n_uav, k_users, k_targets, max_load, recluster_slots=2)
    rng = np.random.default_rng(seed)
    uav, users, targets = random_batch(rng, 2, n_uav, k_users, k_targets, kind)
    hdb, near = HDBSCANAssociator(cfg), NearestAssociator(cfg)
    kept_targets = None
    for t in range(3):  # t = 0 clusters, t = 1 keeps that clustering, t = 2 clusters again
        if t:
            uav = uav + torch.as_tensor(rng.uniform(-4, 4, uav.shape))
            users = users + ground(rng.uniform(-1, 1, users.shape[:-1] + (2,)))
        res_h = hdb.step(t, uav, users, targets)
        res_n = near.step(t, uav, users, targets)
        assert res_h.reclustered == (t % 2 == 0) and not res_n.reclustered
        if not res_h.reclustered:  # targets are re-decided only at a clustering
            assert torch.equal(res_h.serving_target, kept_targets)
        kept_targets = res_h.serving_target
        for res in (res_h, res_n):
            check_valid(res, 2, n_uav, k_users, k_targets, cfg.xi)
            for b in range(2):
                if res.reclustered:
                    check_clustering(res, b, uav, users)
                want_users, want_targets = reference_assoc(
                    uav[b].numpy(),
                    users[b].numpy(),
                    targets[b].numpy(),
                    res.user_labels[b].tolist(),
                    res.uav_cluster[b].tolist(),
                    cfg.xi,
                    serving_target=None
                    if res.reclustered or res is res_n
                    else kept_targets[b].tolist(),
                )
                assert res.serving_user[b].tolist() == want_users
                assert res.serving_target[b].tolist() == want_targets


@settings(max_examples=50, deadline=None)
@given(
    n_ent=st.integers(0, 40),
    n_uav=st.integers(2, 6),
    xi=st.integers(1, 8),
    seed=st.integers(0, 2**32 - 1),
)
def test_closest_pair_first_equals_the_pair_by_pair_loop(n_ent, n_uav, xi, seed):
    """The batched rounds give what fixing one closest pair at a time gives, ties included
    (integer distances make many), with masks, initial loads and entities left unserved."""
    rng = np.random.default_rng(seed)
    dist = rng.integers(0, 12, (3, n_ent, n_uav)).astype(np.float64)
    allowed = rng.random((3, n_ent, n_uav)) < 0.7
    load = rng.integers(0, xi + 1, (3, n_uav))
    serving, new_load = closest_pair_first(
        torch.as_tensor(dist), torch.as_tensor(allowed), torch.as_tensor(load), xi
    )
    for b in range(3):
        want_load = load[b].tolist()
        assert serving[b].tolist() == reference_fill(dist[b], allowed[b], want_load, xi)
        assert new_load[b].tolist() == want_load


# ---------------------------------------------------------------------------- degenerate cases
def two_clusters_layout():
    """Two tight 4-user clusters; the Hungarian optimum gives cluster A (x ~ 195) to UAV 0
    although UAV 1 is nearer to A's users, and cluster B (x ~ 445) to UAV 1; one noise user."""
    a = [[190, 250], [193, 253], [197, 247], [200, 250]]
    b = [[440, 250], [443, 253], [447, 247], [450, 250]]
    noise = [[320, 500]]  # farther from A and B (280 m) than they are apart (240 m)
    uav = air([[[50, 250, 100], [250, 250, 100]]])
    return uav, ground([a + b + noise])


def test_members_go_to_the_uav_holding_their_cluster_and_noise_to_the_nearest():
    uav, users = two_clusters_layout()
    cfg = make_cfg(n_uav=2, k_users=9, k_targets=0)
    res = HDBSCANAssociator(cfg).step(0, uav, users, ground(np.zeros((1, 0, 2))))
    labels = res.user_labels[0]
    assert labels[:4].unique().numel() == 1 and labels[4:8].unique().numel() == 1
    assert labels[0] != labels[4] and labels[8] == -1
    assert res.uav_cluster[0].tolist() == [labels[0].item(), labels[4].item()]
    assert res.serving_user[0].tolist() == [0, 0, 0, 0, 1, 1, 1, 1, 1]
    assert res.cluster_load[0].tolist() == [4, 4] and res.shared[0].tolist() == [False, False]
    # The nearest-UAV scheme would have given A's users to UAV 1.
    near = NearestAssociator(cfg).step(0, uav, users, ground(np.zeros((1, 0, 2))))
    assert near.serving_user[0, :4].tolist() == [1, 1, 1, 1]


def test_members_over_the_cap_spill_to_secondary_coverage():
    """UAV 0 holds a 6-user cluster but xi = 5: its 5 nearest members stay, the farthest moves."""
    a = [[100 + 6 * i, 250] for i in range(6)]  # x = 100 .. 130
    b = [[440, 250], [445, 250]]
    users = ground([a + b])
    uav = air([[[90, 250, 100], [450, 250, 100]]])
    cfg = make_cfg(n_uav=2, k_users=8, k_targets=0, max_load=5)
    res = HDBSCANAssociator(cfg).step(0, uav, users, ground(np.zeros((1, 0, 2))))
    assert res.cluster_load[0].tolist() == [6, 2]
    assert res.serving_user[0].tolist() == [0, 0, 0, 0, 0, 1, 1, 1]


def test_targets_are_counted_in_the_load_first():
    """Two targets next to UAV 0 take two of its xi = 5 places before any user, so one of its
    cluster's four members goes to UAV 1 by secondary coverage."""
    uav, users = two_clusters_layout()
    users = users[:, :8]  # the two clusters only
    targets = ground([[[60, 250], [60, 260]]])
    cfg = make_cfg(n_uav=2, k_users=8, k_targets=2, max_load=5)
    res = HDBSCANAssociator(cfg).step(0, uav, users, targets)
    assert res.serving_target[0].tolist() == [0, 0]
    assert (res.serving_user[0, :4] == 0).sum() == 3
    assert res.serving_user[0, 4:].tolist() == [1, 1, 1, 1]
    load = res.alpha_users.sum(-1) + res.alpha_targets.sum(-1)
    assert load[0].tolist() == [5, 5]


def test_all_users_on_one_point():
    cfg = make_cfg(n_uav=3, k_users=12, k_targets=3)
    rng = np.random.default_rng(1)
    uav, users, targets = random_batch(rng, 1, 3, 12, 3, kind="one_point")
    res = HDBSCANAssociator(cfg).step(0, uav, users, targets)
    check_valid(res, 1, 3, 12, 3, cfg.xi)
    direct = HDBSCAN(min_cluster_size=2, min_samples=2, cluster_selection_epsilon=50.0, copy=True)
    assert res.user_labels[0].tolist() == direct.fit_predict(users[0, :, :2].numpy()).tolist()


def test_all_noise_is_secondary_coverage_which_is_the_nearest_association():
    cfg = make_cfg(n_uav=3, k_users=8, k_targets=2)
    rng = np.random.default_rng(2)
    uav, users, targets = random_batch(rng, 3, 3, 8, 2, kind="chain")
    res = HDBSCANAssociator(cfg).step(0, uav, users, targets)
    assert torch.all(res.user_labels == -1) and torch.all(res.uav_cluster == -1)
    assert torch.isnan(res.centroid_of_uav).all() and torch.all(res.cluster_load == 0)
    near = NearestAssociator(cfg).step(0, uav, users, targets)
    assert torch.equal(res.serving_user, near.serving_user)
    assert torch.equal(res.serving_target, near.serving_target)


@pytest.mark.parametrize("k_users", [0, 1])
def test_fewer_users_than_min_cluster_size_is_all_noise_without_sklearn(k_users, monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("HDBSCAN must not be called")

    monkeypatch.setattr(assoc, "HDBSCAN", refuse)
    cfg = make_cfg(n_uav=2, k_users=k_users, k_targets=2)
    assert cluster_users(np.zeros((k_users, 2)), cfg).tolist() == [-1] * k_users
    uav, users, targets = random_batch(np.random.default_rng(3), 2, 2, k_users, 2)
    res = HDBSCANAssociator(cfg).step(0, uav, users, targets)
    check_valid(res, 2, 2, k_users, 2, cfg.xi)
    assert torch.all(res.uav_cluster == -1)
    no_cluster = torch.full_like(uav, torch.nan)  # guidance is the repulsion alone
    torch.testing.assert_close(res.guidance, guidance_forces(uav, no_cluster, cfg))


def test_more_clusters_than_uavs():
    """Four clusters, two UAVs: each UAV its own cluster; the other two clusters' users by
    secondary coverage."""
    centres = [[60, 60], [440, 60], [60, 440], [440, 440]]
    xy = [[cx + dx, cy + dy] for cx, cy in centres for dx, dy in [(0, 0), (5, 3), (-3, 4)]]
    cfg = make_cfg(n_uav=2, k_users=12, k_targets=0)
    uav = air([[[100, 100, 100], [400, 120, 90]]])
    res = HDBSCANAssociator(cfg).step(0, uav, ground([xy]), ground(np.zeros((1, 0, 2))))
    check_valid(res, 1, 2, 12, 0, cfg.xi)
    labels = res.user_labels[0]
    assert sorted(labels.unique().tolist()) == [0, 1, 2, 3]
    assert res.uav_cluster[0].tolist() == [labels[0].item(), labels[3].item()]
    assert res.shared[0].tolist() == [False, False] and res.cluster_load[0].tolist() == [3, 3]
    assert res.serving_user[0, :3].tolist() == [0, 0, 0]
    assert res.serving_user[0, 3:6].tolist() == [1, 1, 1]


def test_fewer_clusters_than_uavs_share_the_nearest_cluster():
    """Two clusters, four UAVs: each UAV the nearest cluster; sharers split the members by
    distance, each member to the nearest sharing UAV."""
    a = [[100, 250], [104, 253], [96, 247], [100, 256]]
    b = [[400, 250], [404, 253], [396, 247]]
    cfg = make_cfg(n_uav=4, k_users=7, k_targets=0)
    uav = air([[[90, 250, 100], [110, 250, 100], [150, 250, 100], [420, 250, 100]]])
    res = HDBSCANAssociator(cfg).step(0, uav, ground([a + b]), ground(np.zeros((1, 0, 2))))
    check_valid(res, 1, 4, 7, 0, cfg.xi)
    la, lb = res.user_labels[0, 0].item(), res.user_labels[0, 4].item()
    assert res.uav_cluster[0].tolist() == [la, la, la, lb]
    assert res.shared[0].tolist() == [True, True, True, False]
    assert res.cluster_load[0].tolist() == [4, 4, 4, 3]
    d = np_sq_dist(uav[0].numpy(), ground(a).numpy())[:, :3]
    assert res.serving_user[0, :4].tolist() == d.argmin(axis=1).tolist()
    assert res.serving_user[0, 4:].tolist() == [3, 3, 3]


# ---------------------------------------------------------------------------- Algorithm 1 parts
def test_hungarian_assignment_is_optimal_against_brute_force():
    rng = np.random.default_rng(4)
    for _ in range(40):
        n_uav = int(rng.integers(2, 5))
        n_clusters = int(rng.integers(n_uav, 7))
        uav = np.concatenate(
            [rng.uniform(0, AREA, (n_uav, 2)), rng.uniform(80, 120, (n_uav, 1))], 1
        )
        mu = rng.uniform(0, AREA, (n_clusters, 2))
        d = np.linalg.norm(uav[:, None, :] - np.c_[mu, np.zeros(n_clusters)][None], axis=-1)
        got = assign_clusters(uav, mu)
        assert len(set(got.tolist())) == n_uav  # every UAV its own cluster
        best = min(
            sum(d[n, u] for n, u in enumerate(perm))
            for perm in itertools.permutations(range(n_clusters), n_uav)
        )
        assert d[np.arange(n_uav), got].sum() == pytest.approx(best, rel=1e-12)


def test_fewer_clusters_than_uavs_each_takes_its_nearest():
    uav = np.array([[0.0, 0, 100], [300, 0, 100], [310, 10, 80]])
    mu = np.array([[10.0, 0], [290, 0]])
    assert assign_clusters(uav, mu).tolist() == [0, 1, 1]
    assert assign_clusters(uav, np.zeros((0, 2))).tolist() == [-1, -1, -1]


def test_centroids_by_hand():
    xy = np.array([[0.0, 0], [2, 0], [10, 10], [5, 5], [12, 14]])
    labels = np.array([0, 0, 1, -1, 1])
    np.testing.assert_allclose(cluster_centroids(xy, labels), [[1, 0], [11, 12]])
    assert cluster_centroids(xy, np.full(5, -1)).shape == (0, 2)
    with pytest.raises(ValueError, match="labels"):
        cluster_centroids(xy, np.array([0, 0, 2, -1, 2]))  # cluster 1 empty


@settings(max_examples=30, deadline=None)
@given(
    k_users=st.integers(0, 60),
    kind=st.sampled_from(["uniform", "hotspots"]),
    seed=st.integers(0, 2**32 - 1),
)
def test_labels_equal_sklearn_hdbscan_run_directly(k_users, kind, seed):
    cfg = make_cfg(n_uav=3, k_users=k_users, k_targets=0)
    uav, users, targets = random_batch(np.random.default_rng(seed), 2, 3, k_users, 0, kind)
    res = HDBSCANAssociator(cfg).step(0, uav, users, targets)
    for b in range(2):
        xy = users[b, :, :2].numpy()
        if k_users >= 2:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", DeprecationWarning)  # scikit-learn #33219
                direct = HDBSCAN(
                    min_cluster_size=2, min_samples=2, cluster_selection_epsilon=50.0, copy=True
                ).fit_predict(xy)
        else:
            direct = np.full(k_users, -1)
        assert res.user_labels[b].tolist() == direct.tolist()
        assert cluster_users(xy, cfg).tolist() == direct.tolist()


def crash_layouts(n: int = 300):
    """The layouts of scikit-learn #33219 as issue 3 found them (seeds 2, 3, 8, 10 crash)."""
    for seed in range(n):
        rng = np.random.default_rng(seed)
        k = rng.integers(5, 41)
        yield seed, rng.uniform(0, 500, (k, 2))


def test_hdbscan_at_the_paper_epsilon_never_crashes_sklearn_33219():
    """Regression test for scikit-learn #33219: with cluster_selection_epsilon > 0, HDBSCAN raises
    ``TypeError: only 0-dimensional arrays can be converted to Python scalars`` on NumPy >= 2.4
    for about one layout in six (seeds 2, 3, 8, 10 below). Fixed by the bound numpy<2.4 in
    pyproject.toml and constraints.txt; this test fails without it."""
    cfg = ScenarioConfig()
    assert cfg.hdbscan_epsilon_m == 50.0
    failed = []
    for seed, xy in crash_layouts():
        try:
            labels = cluster_users(xy, cfg)
        except TypeError as err:
            failed.append((seed, str(err)))
            continue
        assert labels.shape == (xy.shape[0],)
    assert not failed, f"HDBSCAN crashed on NumPy {np.__version__} (#33219): {failed[:4]}"


def test_regression_layouts_reach_the_code_of_sklearn_33219():
    """The layouts above do run the code that #33219 breaks (on NumPy < 2.4 it warns there, on
    2.4 it raises), so the test above is meaningful. Skips, with a message, once scikit-learn
    neither warns nor raises there, i.e. once #33219 is fixed and the bound may be lifted."""
    seen = []
    for seed, xy in itertools.islice(crash_layouts(), 12):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                HDBSCAN(
                    min_cluster_size=2, min_samples=2, cluster_selection_epsilon=50.0, copy=True
                ).fit_predict(xy)
            except TypeError:  # NumPy >= 2.4: the crash itself
                seen.append(seed)
        if any("ndim > 0 to a scalar" in str(w.message) for w in caught):
            seen.append(seed)
    if not seen:
        pytest.skip("scikit-learn no longer hits #33219's code path: the numpy<2.4 bound may go")
    assert {2, 3, 8, 10} <= set(seen)


# ---------------------------------------------------------------------------- guidance
def test_guidance_points_to_the_centroid_and_is_zero_without_a_cluster():
    cfg = make_cfg()
    uav = air([[[100, 100, 100], [400, 400, 100]]])
    centroid = air([[[200, 100, 0], [np.nan, np.nan, np.nan]]])
    f = guidance_forces(uav, centroid, cfg)
    torch.testing.assert_close(f, air([[[1 / math.sqrt(2), 0, 0], [0, 0, 0]]]))
    # Right above its centroid there is no horizontal pull.
    f = guidance_forces(air([[[0, 0, 90], [400, 0, 90]]]), air([[[0, 0, 0], [300, 0, 0]]]), cfg)
    assert f[0, 0].tolist() == [0, 0, 0] and f[0, 1, 0] < 0


def test_guidance_repulsion_pushes_close_uavs_apart():
    cfg = make_cfg()  # D_rep = 4 * 20 m = 80 m
    none = torch.full((1, 2, 3), torch.nan, dtype=torch.float64)
    f = guidance_forces(air([[[100, 100, 100], [140, 100, 100]]]), none, cfg)
    torch.testing.assert_close(f, air([[[-4, 0, 0], [4, 0, 0]]]))  # (80 / 40)^2 = 4
    # A vertical offset counts in the distance; the force is then projected on (x, y).
    f = guidance_forces(air([[[0, 0, 80], [0, 30, 120]]]), none, cfg)
    torch.testing.assert_close(f, air([[[0, -0.6 * 2.56, 0], [0, 0.6 * 2.56, 0]]]))
    # At or beyond D_rep, no repulsion; coincident UAVs exert none (and nothing is NaN).
    for gap in (80.0, 81.0, 0.0):
        f = guidance_forces(air([[[100, 100, 100], [100 + gap, 100, 100]]]), none, cfg)
        assert torch.all(f == 0)
    # Attraction and repulsion add; three UAVs in a row: the middle one feels both neighbours.
    three = air([[[100, 100, 100], [150, 100, 100], [210, 100, 100]]])
    f = guidance_forces(three, torch.full((1, 3, 3), torch.nan, dtype=torch.float64), cfg)
    torch.testing.assert_close(f[0, 1], air([(80 / 50) ** 2 - (80 / 60) ** 2, 0, 0]))


def test_guidance_of_the_associator_points_each_uav_to_its_assigned_centroid():
    uav, users = two_clusters_layout()
    res = HDBSCANAssociator(make_cfg(n_uav=2, k_users=9, k_targets=0)).step(
        0, uav, users, ground(np.zeros((1, 0, 2)))
    )
    to_centroid = (res.centroid_of_uav - uav)[0, :, :2]
    f = res.guidance[0, :, :2]
    cos = (f * to_centroid).sum(-1) / (f.norm(dim=-1) * to_centroid.norm(dim=-1))
    torch.testing.assert_close(cos, torch.ones(2, dtype=torch.float64))
    assert torch.all(res.centroid_of_uav[0, :, 2] == 0)


# ---------------------------------------------------------------------------- batching, schedule
@pytest.mark.parametrize("scheme", ["proposed", "scheme1"])
def test_batched_equals_looped(scheme):
    """B environments at once give exactly what each gives alone, slot after slot."""
    n_env, n_uav, k_users, k_targets = 5, 3, 20, 3
    cfg = make_cfg(n_uav, k_users, k_targets, max_load=8, scheme=scheme, recluster_slots=3)
    rng = np.random.default_rng(5)
    uav, users, targets = random_batch(rng, n_env, n_uav, k_users, k_targets, "hotspots")
    batched = make_associator(cfg)
    alone = [make_associator(cfg) for _ in range(n_env)]
    for t in range(7):
        uav = uav + torch.as_tensor(rng.uniform(-4, 4, uav.shape))
        users = users + ground(rng.uniform(-2, 2, users.shape[:-1] + (2,)))
        res = batched.step(t, uav, users, targets)
        for b in range(n_env):
            one = alone[b].step(t, uav[b : b + 1], users[b : b + 1], targets[b : b + 1])
            assert one.reclustered == res.reclustered
            for name in AssocResult.__dataclass_fields__:
                if name == "reclustered":
                    continue
                got, want = getattr(res, name)[b : b + 1], getattr(one, name)
                torch.testing.assert_close(got, want, equal_nan=True, rtol=1e-12, atol=1e-12)


def test_reclusters_every_tc_slots_and_after_reset():
    cfg = make_cfg(recluster_slots=4)
    rng = np.random.default_rng(6)
    uav, users, targets = random_batch(rng, 2, 3, 9, 3, "hotspots")
    a = HDBSCANAssociator(cfg)
    flags, labels = [], []
    for t in range(9):
        res = a.step(t, uav, users + ground(rng.uniform(-30, 30, (2, 9, 2))), targets)
        flags.append(res.reclustered)
        labels.append(res.user_labels)
    assert flags == [True, False, False, False, True, False, False, False, True]
    for t in (1, 2, 3):  # users moved, the clustering is kept until the next T_c
        assert torch.equal(labels[t], labels[0])
    a.reset()
    assert a.step(5, uav, users, targets).reclustered


@pytest.mark.parametrize("scheme", ["proposed", "scheme1"])
def test_held_associator_keeps_the_clustering_and_associates_each_repeat(scheme):
    """`held(c)`: every environment repeated c times in a row, no slot re-clusters, and each
    repeat's per-slot association is the one the original gives at the same positions."""
    cfg = make_cfg(recluster_slots=2, scheme=scheme)
    rng = np.random.default_rng(7)
    uav, users, targets = random_batch(rng, 2, 3, 12, 3, "hotspots")
    a = make_associator(cfg)
    a.step(0, uav, users, targets)
    h = a.held(3)
    for t in (1, 2, 3, 4):
        uav = uav + torch.as_tensor(rng.uniform(-4, 4, uav.shape))
        users = users + ground(rng.uniform(-30, 30, (2, 12, 2)))
        rep = [x.repeat_interleave(3, dim=0) for x in (uav, users, targets)]
        res = h.step(t, *rep)
        assert not res.reclustered
        if scheme == "proposed":  # the original's association under its clustering of t = 0
            want = a._associate(uav, users, False)
        else:
            want = a.step(t, uav, users, targets)
        for name in AssocResult.__dataclass_fields__:
            if name == "reclustered":
                continue
            got = getattr(res, name)
            torch.testing.assert_close(
                got, getattr(want, name).repeat_interleave(3, dim=0), equal_nan=True
            )
    with pytest.raises(ValueError, match="copies"):
        a.held(0)
    with pytest.raises(ValueError, match="no clustering"):
        make_associator(make_cfg()).held(2)


def test_follows_input_dtype():
    cfg = make_cfg()
    uav, users, targets = random_batch(np.random.default_rng(7), 2, 3, 9, 3, "hotspots")
    for associator in (HDBSCANAssociator(cfg), NearestAssociator(cfg)):
        res = associator.step(0, uav.float(), users.float(), targets.float())
        for name in ("alpha_users", "alpha_targets", "centroid_of_uav", "guidance"):
            assert getattr(res, name).dtype == torch.float32
            assert getattr(res, name).device == uav.device
        for name in (
            "serving_user",
            "serving_target",
            "user_labels",
            "uav_cluster",
            "cluster_load",
        ):
            assert getattr(res, name).dtype == torch.long
        assert res.shared.dtype == torch.bool


@pytest.mark.parametrize(("k_users", "k_targets"), [(0, 3), (9, 0), (0, 0)])
def test_no_users_or_no_targets(k_users, k_targets):
    cfg = make_cfg(k_users=k_users, k_targets=k_targets)
    uav, users, targets = random_batch(np.random.default_rng(8), 2, 3, k_users, k_targets)
    for associator in (HDBSCANAssociator(cfg), NearestAssociator(cfg)):
        for t in range(2):
            check_valid(associator.step(t, uav, users, targets), 2, 3, k_users, k_targets, cfg.xi)


def test_nearest_associator_has_no_clustering_and_no_guidance():
    cfg = make_cfg(scheme="scheme2")
    assert isinstance(make_associator(cfg), NearestAssociator)
    assert isinstance(make_associator(make_cfg(scheme="scheme4")), HDBSCANAssociator)
    uav, users, targets = random_batch(np.random.default_rng(9), 2, 3, 9, 3, "hotspots")
    res = make_associator(cfg).step(0, uav, users, targets)
    assert not res.reclustered and torch.all(res.guidance == 0)
    assert torch.all(res.user_labels == -1) and torch.all(res.uav_cluster == -1)
    assert torch.isnan(res.centroid_of_uav).all() and not res.shared.any()


def test_bad_inputs_are_refused():
    cfg = make_cfg()
    uav, users, targets = random_batch(np.random.default_rng(10), 2, 3, 9, 3)
    a = HDBSCANAssociator(cfg)
    with pytest.raises(ValueError, match="uav_pos"):
        a.step(0, uav[0], users, targets)
    with pytest.raises(ValueError, match="user_pos"):
        a.step(0, uav, users[:1], targets)
    with pytest.raises(ValueError, match="xi"):
        a.step(0, uav, torch.cat([users] * 3, dim=1), targets)  # 27 + 3 > xi * N = 18
    a.step(0, uav, users, targets)
    with pytest.raises(ValueError, match="reset"):
        a.step(1, uav, users[:, :5], targets)  # K_c changed between clusterings
