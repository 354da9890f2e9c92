"""User and target association: Algorithm 1 of the paper and the nearest-UAV baseline (model.md §6).

Two associators share one interface, ``reset()`` and ``step(t, uav_pos, user_pos, target_pos)``,
and return an `AssocResult`; `make_associator` picks one by ``cfg.uses_clustering``:

- `HDBSCANAssociator` (proposed, schemes 3 and 4), Algorithm 1. Every T_c slots (and on the first
  call after `reset`) it re-clusters: HDBSCAN on the users' (x, y) (`cluster_users`), centroids
  mu_u (`cluster_centroids`), the UAV-to-cluster assignment (`assign_clusters`: Hungarian when
  U >= N, nearest cluster otherwise) and the targets' UAVs. Every slot it associates the users:
  cluster members to the UAV that holds their cluster, the rest by secondary coverage, and
  computes the guidance forces F_n (`guidance_forces`).
- `NearestAssociator` (schemes 1 and 2): every slot, targets and then users each to the nearest
  UAV with spare load; no clustering, F = 0.

Processing order (deterministic; the paper says only "nearest UAV with spare load"). Every
load-capped association step is *closest pair first* (`closest_pair_first`): among the entities
still unserved and the (entity, UAV) pairs still allowed whose UAV has spare load (fewer than xi
entities), the pair with the smallest 3-D distance |L_n - L_k| is fixed next; exact ties go to
the lower entity index, then the lower UAV index (the associators compare squared distances,
which order the same way and need no square root). When no cap binds this is simply each entity's
nearest allowed UAV; when one binds, the entities farthest from a full UAV move on to their next
nearest. The steps, in order, each starting from the loads the previous ones left:

1. Targets (counted in the load first, model.md §6): any UAV. `HDBSCANAssociator` decides them at
   each clustering and keeps them until the next one; `NearestAssociator` every slot.
2. `HDBSCANAssociator` only: cluster members, each allowed only the UAVs holding its cluster;
   so a member goes to the nearest UAV of those sharing its cluster, or to the next nearest
   sharing one when that is full.
3. Every user still unserved (noise, a member of a cluster no UAV holds, a member over the cap),
   and for `NearestAssociator` every user: any UAV ("secondary coverage").

Since xi * N >= K_c + K_s (checked), step 3 always finds a UAV: every entity gets exactly one
(17j) and no UAV ever serves more than xi.

Between two clusterings the labels, the UAV-to-cluster assignment, the centroids (computed from
the users' positions at the clustering, as in Algorithm 1) and the targets' UAVs are kept; the
distances of steps 2-3 and the guidance use the positions of the current slot.

Shapes: ``B`` environments of a batch, ``N`` UAVs, ``K_c`` users, ``K_s`` targets, ``U``
clusters. Positions are metres; ground entities lie at z = 0.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import sklearn
import torch
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import pdist, squareform
from sklearn.cluster import HDBSCAN

from maisac.config import ScenarioConfig

__all__ = [
    "AssocResult",
    "HDBSCANAssociator",
    "NearestAssociator",
    "assign_clusters",
    "closest_pair_first",
    "cluster_centroids",
    "cluster_users",
    "guidance_forces",
    "make_associator",
]


# ---------------------------------------------------------------------------- Algorithm 1 parts
def cluster_users(user_xy: np.ndarray, cfg: ScenarioConfig) -> np.ndarray:
    r"""HDBSCAN labels of the communication users (Algorithm 1, line 4; model.md §6).

    scikit-learn's ``HDBSCAN(min_cluster_size, min_samples, cluster_selection_epsilon)`` with the
    config's values (2, 2 and 10 % of the area side = 50 m by default). Label -1 is noise, which
    Algorithm 1 ignores. With fewer users than ``min_cluster_size`` (or than ``min_samples``,
    which scikit-learn refuses) every user is noise and scikit-learn is not called.

    Needs NumPy < 2.4: scikit-learn #33219 makes HDBSCAN with ``cluster_selection_epsilon > 0``
    raise ``TypeError`` on NumPy >= 2.4 for some layouts (about one in six random ones).

    Input
    -----
    user_xy : [K_c, 2], float
        Users' ground coordinates (x, y), m.

    cfg : ScenarioConfig
        Source of ``hdbscan_min_cluster_size``, ``hdbscan_min_samples`` and
        ``hdbscan_epsilon_m``.

    Output
    ------
    labels : [K_c], int64
        Cluster of each user, 0..U-1 (every cluster non-empty), or -1 for noise.
    """
    user_xy = np.asarray(user_xy, dtype=np.float64)
    if user_xy.ndim != 2 or user_xy.shape[1] != 2:
        raise ValueError(f"user_xy: expected shape (K_c, 2), got {user_xy.shape}")
    if not np.all(np.isfinite(user_xy)):
        raise ValueError("user_xy: contains NaN or infinite coordinates")
    k_c = user_xy.shape[0]
    if k_c < max(cfg.hdbscan_min_cluster_size, cfg.hdbscan_min_samples):
        return np.full(k_c, -1, dtype=np.int64)
    # Euclidean distances given as a precomputed matrix: the same labels as metric="euclidean"
    # (a test checks), without the neighbour-tree set-up and input validation that cost
    # about 2 ms a call on a handful of users (B environments re-cluster every T_c slots).
    model = HDBSCAN(
        min_cluster_size=cfg.hdbscan_min_cluster_size,
        min_samples=cfg.hdbscan_min_samples,
        cluster_selection_epsilon=cfg.hdbscan_epsilon_m,
        metric="precomputed",
        copy=True,
    )
    with warnings.catch_warnings():
        # NumPy < 2.4 only warns where 2.4 raises (scikit-learn #33219, the reason for the
        # numpy<2.4 bound); the warning is known and says nothing more, so it is silenced here.
        warnings.filterwarnings(
            "ignore",
            message="Conversion of an array with ndim > 0 to a scalar",
            category=DeprecationWarning,
        )
        try:
            with sklearn.config_context(assume_finite=True, skip_parameter_validation=True):
                labels = model.fit_predict(squareform(pdist(user_xy)))
        except TypeError as err:
            if "0-dimensional arrays" in str(err):
                raise TypeError(
                    f"HDBSCAN failed with NumPy {np.__version__}: scikit-learn issue #33219 "
                    "(cluster_selection_epsilon > 0 on NumPy >= 2.4); install numpy<2.4 "
                    "(see constraints.txt)"
                ) from err
            raise
    return labels.astype(np.int64)


def cluster_centroids(user_xy: np.ndarray, labels: np.ndarray) -> np.ndarray:
    r"""Centroid of each cluster (Algorithm 1, line 5).

    .. math:: \mu_u = \frac{1}{|C_u|} \sum_{L_k \in C_u} L_k

    Noise users (label -1) are ignored.

    Input
    -----
    user_xy : [K_c, 2], float
        Users' ground coordinates (x, y), m.

    labels : [K_c], int
        Cluster labels 0..U-1 with every cluster non-empty (as `cluster_users` returns), or -1.

    Output
    ------
    centroids : [U, 2], float64
        mu_u (x, y), m. U = max(labels) + 1, 0 when every user is noise.
    """
    user_xy = np.asarray(user_xy, dtype=np.float64).reshape(-1, 2)
    labels = np.asarray(labels, dtype=np.int64)
    if labels.shape != (user_xy.shape[0],):
        raise ValueError(f"labels: expected shape ({user_xy.shape[0]},), got {labels.shape}")
    members = labels >= 0
    n_clusters = int(labels.max()) + 1 if members.any() else 0
    counts = np.bincount(labels[members], minlength=n_clusters)
    if (counts == 0).any():
        raise ValueError("labels: clusters must be numbered 0..U-1, each with a member")
    sums = np.zeros((n_clusters, 2))
    np.add.at(sums, labels[members], user_xy[members])
    return sums / counts[:, None]


def assign_clusters(uav_pos: np.ndarray, centroids: np.ndarray) -> np.ndarray:
    r"""The cluster each UAV is assigned to (Algorithm 1, lines 6-10).

    .. math:: d_{nu} = \| L_n - (\mu_u, 0) \|

    If U >= N, the Hungarian algorithm (scipy's ``linear_sum_assignment``) gives every UAV its own
    cluster, minimising sum_n d_{n u(n)}. If 0 < U < N, each UAV takes its nearest cluster,
    ``argmin_u d_nu`` (ties to the lower cluster index), so several UAVs may share one and some
    clusters may have none. If U = 0, no UAV has a cluster.

    Input
    -----
    uav_pos : [N, 3], float
        UAV positions L_n, m.

    centroids : [U, 2], float
        Cluster centroids mu_u (x, y), m; they lie on the ground (z = 0).

    Output
    ------
    uav_cluster : [N], int64
        u(n), the cluster of each UAV, or -1 when U = 0.
    """
    uav_pos = np.asarray(uav_pos, dtype=np.float64).reshape(-1, 3)
    centroids = np.asarray(centroids, dtype=np.float64).reshape(-1, 2)
    n_uav, n_clusters = uav_pos.shape[0], centroids.shape[0]
    if n_clusters == 0:
        return np.full(n_uav, -1, dtype=np.int64)
    mu = np.concatenate([centroids, np.zeros((n_clusters, 1))], axis=1)
    d = np.linalg.norm(uav_pos[:, None, :] - mu[None, :, :], axis=-1)  # (N, U)
    if n_clusters >= n_uav:
        rows, cols = linear_sum_assignment(d)
        uav_cluster = np.empty(n_uav, dtype=np.int64)
        uav_cluster[rows] = cols
        return uav_cluster
    return np.argmin(d, axis=1).astype(np.int64)


def closest_pair_first(
    dist: torch.Tensor, allowed: torch.Tensor, load: torch.Tensor, xi: int
) -> tuple[torch.Tensor, torch.Tensor]:
    r"""Nearest-UAV association under the load cap xi, closest pair first (model.md §6).

    Repeatedly fixes the allowed (entity k, UAV n) pair of smallest ``dist`` among unserved
    entities and UAVs with ``load < xi``; exact ties go to the lower k, then the lower n. An
    entity whose allowed UAVs are all full stays unserved (-1). Batched over B; computed in at
    most N + 1 rounds rather than K steps: in each round every unserved entity takes its
    nearest open allowed UAV, in order of that distance, up to the first entity that would
    exceed its UAV's cap, which is exactly what pair-by-pair processing does up to that point
    (and that UAV is then full).

    Input
    -----
    dist : [B, K, N], float
        Distances |L_n - L_k|, m, or any increasing function of them (squared distances).

    allowed : [B, K, N], bool
        Pairs that may be used.

    load : [B, N], long
        Entities each UAV already serves.

    xi : int
        Load cap.

    Output
    ------
    serving : [B, K], long
        UAV of each entity, or -1.

    load : [B, N], long
        ``load`` plus the entities assigned here.
    """
    n_env, n_ent, n_uav = dist.shape
    cost = torch.where(allowed, dist, torch.inf)
    serving = torch.full((n_env, n_ent), -1, dtype=torch.long, device=dist.device)
    load = load.clone()
    uavs = torch.arange(n_uav, device=dist.device)
    for _ in range(n_uav + 1):  # each round but the last fills a UAV
        usable = (load < xi).unsqueeze(1) & (serving < 0).unsqueeze(2)
        open_cost = torch.where(usable, cost, torch.inf)
        best = open_cost.argmin(dim=-1)  # ties to the lower UAV index
        best_d = open_cost.gather(-1, best.unsqueeze(-1)).squeeze(-1)
        candidate = torch.isfinite(best_d)
        if not bool(candidate.any()):
            break
        order = torch.sort(best_d, dim=-1, stable=True).indices  # ties to the lower entity
        best_o, candidate_o = best.gather(1, order), candidate.gather(1, order)
        in_group = (best_o.unsqueeze(-1) == uavs) & candidate_o.unsqueeze(-1)  # (B, K, N)
        rank = in_group.cumsum(dim=1).gather(-1, best_o.unsqueeze(-1)).squeeze(-1)
        over = candidate_o & (rank > (xi - load).gather(-1, best_o))
        take_o = candidate_o & (over.cumsum(dim=1) == 0)  # everyone before the first overflow
        take = torch.zeros_like(take_o).scatter(1, order, take_o)
        serving = torch.where(take, best, serving)
        load = load + _count(torch.where(take, best, -1), n_uav)
    return serving, load


def guidance_forces(
    uav_pos: torch.Tensor, centroid_of_uav: torch.Tensor, cfg: ScenarioConfig
) -> torch.Tensor:
    r"""Guidance force of each UAV: pull to its cluster, push from close UAVs (model.md §6).

    .. math::
        F_n = P_{xy}\Big[ \frac{\mu_{u(n)} - L_n}{\|\mu_{u(n)} - L_n\|}
              + \sum_{m \ne n,\ \|L_n - L_m\| < D_{rep}}
                \frac{L_n - L_m}{\|L_n - L_m\|} \Big(\frac{D_{rep}}{\|L_n - L_m\|}\Big)^2 \Big]

    P_xy keeps x and y and sets z to 0, so F_z = 0. The attraction is the (x, y) part of the 3-D
    unit vector from L_n to the centroid (at z = 0). This is a choice: the plain "unit(mu - L_n)
    projected on x,y" reads either way; projecting after normalising keeps its length at most 1
    and makes it shrink smoothly to 0 as the UAV comes over its centroid, where the horizontal
    direction is undefined. A UAV without a cluster (NaN centroid) has no attraction. The
    repulsion uses 3-D distances, D_rep = ``cfg.repulsion_range_m`` (4 D_0), and is 1 at D_rep,
    growing as the UAVs close in; two UAVs at exactly the same point exert none on each other
    (no direction is defined).

    Input
    -----
    uav_pos : [B, N, 3], float
        UAV positions L_n, m.

    centroid_of_uav : [B, N, 3], float
        Each UAV's assigned centroid (mu, 0), m; NaN rows for a UAV without a cluster.

    cfg : ScenarioConfig
        Source of ``repulsion_range_m``.

    Output
    ------
    force : [B, N, 3], float
        F_n, dimensionless, same dtype and device as ``uav_pos``; ``force[..., 2] == 0``.
    """
    # Attraction: unit vector L_n -> mu_{u(n)}, zero without a cluster.
    has_cluster = ~torch.isnan(centroid_of_uav).any(dim=-1, keepdim=True)
    to_centroid = torch.where(has_cluster, centroid_of_uav - uav_pos, torch.zeros_like(uav_pos))
    dist_c = _norm3(to_centroid).unsqueeze(-1)
    attraction = torch.where(
        dist_c > 0, to_centroid / torch.where(dist_c > 0, dist_c, 1.0), torch.zeros_like(uav_pos)
    )

    # Repulsion: sum over m != n closer than D_rep of unit(L_n - L_m) (D_rep / d_nm)^2.
    d_rep = cfg.repulsion_range_m
    away = uav_pos[:, :, None, :] - uav_pos[:, None, :, :]  # (B, N, N, 3): L_n - L_m
    d_nm = _norm3(away)
    close = (d_nm > 0) & (d_nm < d_rep)  # excludes m = n (d = 0)
    d_safe = torch.where(close, d_nm, 1.0)
    scale = torch.where(close, d_rep**2 / d_safe**3, 0.0)  # unit vector / d times (D_rep / d)^2
    repulsion = (away * scale.unsqueeze(-1)).sum(dim=2)

    force = attraction + repulsion
    return torch.cat([force[..., :2], torch.zeros_like(force[..., 2:])], dim=-1)


# ---------------------------------------------------------------------------- result
@dataclass(frozen=True)
class AssocResult:
    """Association of one slot, for a batch of B environments (model.md §6, 17j).

    Float fields have the dtype of the input positions, all fields their device.
    """

    alpha_users: torch.Tensor
    """[B, N, K_c] alpha_{n,k} in {0, 1}, one 1 per column: UAV n serves user k (17j)."""
    alpha_targets: torch.Tensor
    """[B, N, K_s] alpha_{n,k} in {0, 1}, one 1 per column: UAV n senses target k."""
    serving_user: torch.Tensor
    """[B, K_c] long, the UAV serving each user (argmax of ``alpha_users`` over N)."""
    serving_target: torch.Tensor
    """[B, K_s] long, the UAV associated with each target (its sensing transmitter)."""
    user_labels: torch.Tensor
    """[B, K_c] long, HDBSCAN label of each user; -1 for noise and without clustering."""
    uav_cluster: torch.Tensor
    """[B, N] long, u(n), the cluster assigned to each UAV; -1 for none."""
    centroid_of_uav: torch.Tensor
    """[B, N, 3] float, (mu_{u(n)}, 0), m; NaN for a UAV without a cluster."""
    cluster_load: torch.Tensor
    """[B, N] long, number of users in the UAV's assigned cluster; 0 for none."""
    shared: torch.Tensor
    """[B, N] bool, the UAV's cluster is also assigned to at least one other UAV."""
    guidance: torch.Tensor
    """[B, N, 3] float, guidance force F_n (`guidance_forces`); zeros without clustering."""
    reclustered: bool
    """True when this slot ran HDBSCAN (t % T_c == 0, or the first call after a reset)."""


# ---------------------------------------------------------------------------- batched helpers
def _norm3(v: torch.Tensor) -> torch.Tensor:
    """Euclidean norm over a last axis of size 3, written out so batched equals looped exactly."""
    return torch.sqrt(v[..., 0] ** 2 + v[..., 1] ** 2 + v[..., 2] ** 2)


def _sq_distances(uav_pos: torch.Tensor, point_pos: torch.Tensor) -> torch.Tensor:
    """[B, K, N] squared 3-D distances |L_n - L_k|^2 from [B, N, 3] UAVs and [B, K, 3] points."""
    v = point_pos[:, :, None, :] - uav_pos[:, None, :, :]
    return v[..., 0] ** 2 + v[..., 1] ** 2 + v[..., 2] ** 2


def _count(serving: torch.Tensor, n_uav: int) -> torch.Tensor:
    """[B, N] long: how many entities of [B, K] ``serving`` each UAV has (-1 is nobody)."""
    uavs = torch.arange(n_uav, device=serving.device)
    return (serving.unsqueeze(1) == uavs[None, :, None]).sum(dim=-1)


def _alpha(serving: torch.Tensor, n_uav: int, dtype: torch.dtype) -> torch.Tensor:
    """[B, N, K] one-hot alpha from [B, K] ``serving``."""
    uavs = torch.arange(n_uav, device=serving.device)
    return (serving.unsqueeze(1) == uavs[None, :, None]).to(dtype)


def _check_inputs(
    uav_pos: torch.Tensor, user_pos: torch.Tensor, target_pos: torch.Tensor, xi: int
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Validate the shapes; cast users and targets to the UAVs' dtype and device."""
    for name, x in (("uav_pos", uav_pos), ("user_pos", user_pos), ("target_pos", target_pos)):
        if not isinstance(x, torch.Tensor):
            raise ValueError(f"{name}: expected a torch.Tensor, got {type(x).__name__}")
        if x.ndim != 3 or x.shape[-1] != 3 or x.shape[0] != uav_pos.shape[0]:
            raise ValueError(f"{name}: expected shape (B, *, 3) with one B, got {tuple(x.shape)}")
    if not uav_pos.is_floating_point():
        raise ValueError(f"uav_pos: expected a floating dtype, got {uav_pos.dtype}")
    n_uav, n_ent = uav_pos.shape[1], user_pos.shape[1] + target_pos.shape[1]
    if xi * n_uav < n_ent:
        raise ValueError(
            f"xi * N = {xi} * {n_uav} < K_c + K_s = {n_ent}: not everyone could be served (17j)"
        )
    like = {"dtype": uav_pos.dtype, "device": uav_pos.device}
    return uav_pos, user_pos.to(**like), target_pos.to(**like)


# ---------------------------------------------------------------------------- associators
class HDBSCANAssociator:
    """Algorithm 1: HDBSCAN clustering every T_c slots, association and guidance every slot.

    See the module docstring for the order of the steps and the tie-breaking. Clustering runs
    per environment (scikit-learn has no batch axis); the per-slot association is batched over B.

    Parameters
    ----------
    cfg : ScenarioConfig
        Uses ``recluster_slots`` (T_c), ``xi``, the HDBSCAN settings and ``repulsion_range_m``.
    """

    def __init__(self, cfg: ScenarioConfig) -> None:
        self.cfg = cfg
        self.reset()

    def reset(self) -> None:
        """Forget the clustering; the next `step` re-clusters whatever its ``t``."""
        self._state: dict[str, torch.Tensor] | None = None
        self._hold = False

    def held(self, copies: int) -> HDBSCANAssociator:
        """An associator that keeps this one's clustering, each environment repeated ``copies``
        times in a row (row b * copies + c is environment b), and never re-clusters: its `step`
        runs the per-slot association (steps 2-3) and guidance at the positions it is given. A
        planner's imagined slots hold the clustering within their horizon this way
        (`maisac.planner`)."""
        if copies < 1:
            raise ValueError(f"copies: must be >= 1, got {copies}")
        if self._state is None:
            raise ValueError("held: no clustering to hold yet (step() has not run since reset())")
        out = HDBSCANAssociator(self.cfg)
        out._state = {k: v.repeat_interleave(copies, dim=0) for k, v in self._state.items()}
        out._hold = True
        return out

    def step(
        self, t: int, uav_pos: torch.Tensor, user_pos: torch.Tensor, target_pos: torch.Tensor
    ) -> AssocResult:
        """Associate slot ``t``, re-clustering first when ``t % T_c == 0`` or after a reset.

        Input
        -----
        t : int
            Slot index within the episode.

        uav_pos : [B, N, 3], float
            UAV positions L_n, m.

        user_pos : [B, K_c, 3], float
            Communication users' positions, m (z = 0).

        target_pos : [B, K_s, 3], float
            Sensing targets' positions, m (z = 0).

        Output
        ------
        result : AssocResult
        """
        uav_pos, user_pos, target_pos = _check_inputs(uav_pos, user_pos, target_pos, self.cfg.xi)
        reclustered = self._state is None or (t % self.cfg.recluster_slots == 0 and not self._hold)
        if reclustered:
            self.recluster(uav_pos, user_pos, target_pos)
        else:
            self._check_state(uav_pos, user_pos, target_pos)
        return self._associate(uav_pos, user_pos, reclustered)

    def recluster(
        self, uav_pos: torch.Tensor, user_pos: torch.Tensor, target_pos: torch.Tensor
    ) -> None:
        """Algorithm 1 lines 3-10 for each environment, and the targets' UAVs (step 1).

        Same inputs as `step`, which calls it; stores the clustering that the following slots
        use (public so that a caller, or a benchmark, can re-cluster at will).
        """
        uav_pos, user_pos, target_pos = _check_inputs(uav_pos, user_pos, target_pos, self.cfg.xi)
        like = {"dtype": uav_pos.dtype, "device": uav_pos.device}
        n_env, n_uav = uav_pos.shape[:2]
        uav_np = uav_pos.detach().cpu().numpy().astype(np.float64)
        user_np = user_pos.detach().cpu().numpy().astype(np.float64)
        labels = np.empty((n_env, user_np.shape[1]), dtype=np.int64)
        uav_cluster = np.empty((n_env, n_uav), dtype=np.int64)
        centroid = np.full((n_env, n_uav, 3), np.nan)
        for b in range(n_env):
            xy = user_np[b, :, :2]
            labels[b] = cluster_users(xy, self.cfg)
            mu = cluster_centroids(xy, labels[b])
            uav_cluster[b] = assign_clusters(uav_np[b], mu)
            held = uav_cluster[b] >= 0
            centroid[b, held, :2] = mu[uav_cluster[b, held]]
            centroid[b, held, 2] = 0.0

        labels_t = torch.as_tensor(labels, device=uav_pos.device)
        cluster_t = torch.as_tensor(uav_cluster, device=uav_pos.device)
        held = cluster_t >= 0
        in_cluster = (labels_t.unsqueeze(1) == cluster_t.unsqueeze(2)) & held.unsqueeze(2)
        same = cluster_t.unsqueeze(2) == cluster_t.unsqueeze(1)  # (B, N, N)
        other = ~torch.eye(n_uav, dtype=torch.bool, device=uav_pos.device)
        dist_t = _sq_distances(uav_pos, target_pos)
        serving_target, _ = closest_pair_first(
            dist_t,
            torch.ones_like(dist_t, dtype=torch.bool),
            torch.zeros((n_env, n_uav), dtype=torch.long, device=uav_pos.device),
            self.cfg.xi,
        )
        self._state = {
            "user_labels": labels_t,
            "uav_cluster": cluster_t,
            "centroid_of_uav": torch.as_tensor(centroid, **like),
            "cluster_load": in_cluster.sum(dim=-1),
            "shared": (same & other).any(dim=-1) & held,
            "serving_target": serving_target,
        }

    def _associate(
        self, uav_pos: torch.Tensor, user_pos: torch.Tensor, reclustered: bool
    ) -> AssocResult:
        """Per-slot association (steps 2-3 after the stored targets) and guidance, batched,
        with the clustering of the last `recluster`; inputs checked by `step`."""
        s = self._state
        n_uav = uav_pos.shape[1]
        serving_target = s["serving_target"]
        load = _count(serving_target, n_uav)  # targets are counted first

        dist_u = _sq_distances(uav_pos, user_pos)  # (B, K_c, N)
        labels = s["user_labels"].unsqueeze(-1)
        member = (labels >= 0) & (labels == s["uav_cluster"].unsqueeze(1))
        serving_user, load = closest_pair_first(dist_u, member, load, self.cfg.xi)
        left = (serving_user < 0).unsqueeze(-1).expand_as(dist_u)
        secondary, load = closest_pair_first(dist_u, left, load, self.cfg.xi)
        serving_user = torch.where(serving_user < 0, secondary, serving_user)

        centroid = s["centroid_of_uav"]
        return AssocResult(
            alpha_users=_alpha(serving_user, n_uav, uav_pos.dtype),
            alpha_targets=_alpha(serving_target, n_uav, uav_pos.dtype),
            serving_user=serving_user,
            serving_target=serving_target.clone(),
            user_labels=s["user_labels"].clone(),
            uav_cluster=s["uav_cluster"].clone(),
            centroid_of_uav=centroid.clone(),
            cluster_load=s["cluster_load"].clone(),
            shared=s["shared"].clone(),
            guidance=guidance_forces(uav_pos, centroid, self.cfg),
            reclustered=reclustered,
        )

    def _check_state(
        self, uav_pos: torch.Tensor, user_pos: torch.Tensor, target_pos: torch.Tensor
    ) -> None:
        """Refuse a batch whose sizes differ from the stored clustering's."""
        s = self._state
        got = (uav_pos.shape[0], uav_pos.shape[1], user_pos.shape[1], target_pos.shape[1])
        want = (*s["uav_cluster"].shape, s["user_labels"].shape[1], s["serving_target"].shape[1])
        if got != want:
            raise ValueError(
                f"(B, N, K_c, K_s) = {got} differs from the clustering's {want}: call reset() first"
            )


class NearestAssociator:
    """Nearest-UAV association of schemes 1 and 2 (model.md §6): every slot, no clustering, F = 0.

    Targets and then users, each to the nearest UAV with spare load (closest pair first, see the
    module docstring). Same interface as `HDBSCANAssociator`; the clustering fields of the result
    say "none" (labels and clusters -1, centroids NaN, loads 0, nothing shared).

    Parameters
    ----------
    cfg : ScenarioConfig
        Uses ``xi``.
    """

    def __init__(self, cfg: ScenarioConfig) -> None:
        self.cfg = cfg

    def reset(self) -> None:
        """Nothing to forget: the association depends on the current slot only."""

    def held(self, copies: int) -> NearestAssociator:
        """The same association for ``copies`` repeats of each environment (it holds nothing);
        the interface of `HDBSCANAssociator.held`."""
        if copies < 1:
            raise ValueError(f"copies: must be >= 1, got {copies}")
        return NearestAssociator(self.cfg)

    def step(
        self, t: int, uav_pos: torch.Tensor, user_pos: torch.Tensor, target_pos: torch.Tensor
    ) -> AssocResult:
        """Associate slot ``t`` (``t`` is unused); inputs and output as `HDBSCANAssociator.step`."""
        uav_pos, user_pos, target_pos = _check_inputs(uav_pos, user_pos, target_pos, self.cfg.xi)
        n_env, n_uav = uav_pos.shape[:2]
        device = uav_pos.device
        dist_t = _sq_distances(uav_pos, target_pos)
        dist_u = _sq_distances(uav_pos, user_pos)
        load = torch.zeros((n_env, n_uav), dtype=torch.long, device=device)
        serving_target, load = closest_pair_first(
            dist_t, torch.ones_like(dist_t, dtype=torch.bool), load, self.cfg.xi
        )
        serving_user, _ = closest_pair_first(
            dist_u, torch.ones_like(dist_u, dtype=torch.bool), load, self.cfg.xi
        )
        none = torch.full((n_env, n_uav), -1, dtype=torch.long, device=device)
        return AssocResult(
            alpha_users=_alpha(serving_user, n_uav, uav_pos.dtype),
            alpha_targets=_alpha(serving_target, n_uav, uav_pos.dtype),
            serving_user=serving_user,
            serving_target=serving_target,
            user_labels=torch.full_like(serving_user, -1),
            uav_cluster=none,
            centroid_of_uav=torch.full_like(uav_pos, torch.nan),
            cluster_load=torch.zeros_like(none),
            shared=torch.zeros_like(none, dtype=torch.bool),
            guidance=torch.zeros_like(uav_pos),
            reclustered=False,
        )


def make_associator(cfg: ScenarioConfig) -> HDBSCANAssociator | NearestAssociator:
    """The associator of ``cfg.scheme`` (model.md §8): HDBSCAN if it clusters, else nearest."""
    return HDBSCANAssociator(cfg) if cfg.uses_clustering else NearestAssociator(cfg)
