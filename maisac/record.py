"""Rerun recordings of one episode of `MAISACEnv` (model.md §7; issue 4's "see what happens").

`record_episode` runs one episode of a single environment under a policy and logs it to a
``.rrd`` file through its own `rerun.RecordingStream` (never the global one, so recordings made in
tests or parallel runs do not mix). No viewer is needed to write the file; open it afterwards with
``rerun path.rrd``, or pass ``spawn=True`` to also stream it to a freshly started viewer.

Every slot t = 0 .. T-1 is one time point ``t`` of the sequence timeline ``"slot"``. The scene
at slot t is the state the action of slot t was taken in (positions, attitude, association), the
beams are that action's beams, and the time series are the ``info`` of that step.

Entity paths (x, y, z in metres, z up; ``n`` UAV index, ``k`` user or target index, ``m``
antenna index):

| path | archetype | content |
|---|---|---|
| ``world`` | ViewCoordinates | RIGHT_HAND_Z_UP (static) |
| ``world/flight_box`` | Boxes3D | [0, A]^2 x [z_min, z_max], wireframe (static) |
| ``world/uavs`` | Points3D | UAV positions L_n, labelled ``UAV n`` |
| ``world/trails`` | LineStrips3D | each UAV's path from slot 0 to slot t |
| ``world/users`` | Points3D | users ``u{k}``, coloured by their serving UAV |
| ``world/targets`` | Boxes3D | targets ``t{k}``, coloured by their transmitter UAV |
| ``world/centroids`` | Points3D | cluster centroid (mu_u(n), 0) of each UAV with a cluster |
| ``world/array_axis`` | Arrows3D | compensated array axis of each UAV (eq. 5), A/15 long |
| ``world/beams`` | Arrows3D | UAV -> each served entity, length = distance x G/M |
| ``world/bistatic`` | LineStrips3D | tx UAV -> target -> rx UAV; green: Gamma >= thr, red: not |
| ``metrics/sum_rate_mbps`` | Scalars | sum rate, Mbit/s |
| ``reward/reward`` | Scalars | reward (20) |
| ``reward/spectral_efficiency`` | Scalars | sum_k log2(1 + gamma_k), bit/s/Hz |
| ``sinr/users/u{k}`` | Scalars | user k's SINR gamma_k, dB |
| ``sinr/targets/t{k}`` | Scalars | target k's sensing SINR Gamma_k, dB |
| ``sinr/targets/threshold`` | Scalars | Gamma_thr, dB |
| ``beam_gain/users/u{k}`` | Scalars | G/M of the beam serving user k, dB |
| ``beam_gain/targets/t{k}`` | Scalars | G/M of the beam illuminating target k, dB |
| ``penalties/sensing`` | Scalars | the sensing penalty of (20), reward units |
| ``penalties/collisions`` | Scalars | UAV pairs closer than D_0 (count) |
| ``antennas/uav{n}/m{m}`` | Scalars | antenna position r_{n,m} along the array axis, m |
| ``events`` | TextLog | re-clustering and collisions |
| ``config`` | TextDocument | the scenario config as JSON (static) |

The beam gain toward a served entity e of UAV n is G = |a_{n,e}(r_n)^H w_{n,e}|^2 in [0, M]
(eq. 6 steering vector, unit-norm beam w), the array gain the beam gives that entity's direction;
G/M = 1 for a maximum-ratio beam. SINRs and gains in dB are floored at -100 dB (zero power gives
zero SINR, which has no dB value).
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
import torch

from maisac.antenna import cos_steering, steering_vector
from maisac.config import lin_to_db
from maisac.env import MAISACEnv
from maisac.runfolder import make_folder
from maisac.sensing import sensing_ok_fraction

__all__ = ["record_episode", "POLICIES", "DB_FLOOR"]

POLICIES = ("heuristic", "random")
"""Policies `record_episode` accepts by name (any callable obs -> action is accepted too)."""

DB_FLOOR = -100.0
"""Floor of every logged dB value (a zero SINR or gain would be -inf dB)."""

# One colour per UAV (matplotlib's tab10), reused cyclically for more than ten UAVs.
_PALETTE = np.array(
    [
        [31, 119, 180],
        [255, 127, 14],
        [44, 160, 44],
        [214, 39, 40],
        [148, 103, 189],
        [140, 86, 75],
        [227, 119, 194],
        [127, 127, 127],
        [188, 189, 34],
        [23, 190, 207],
    ],
    dtype=np.uint8,
)
_OK = (40, 200, 40)
_NOT_OK = (220, 30, 30)
_GREY = (150, 150, 150)


def _uav_colors(idx: np.ndarray) -> np.ndarray:
    """RGB of UAV idx (any shape of ints) -> [..., 3] uint8."""
    return _PALETTE[np.asarray(idx) % len(_PALETTE)]


def _db(x: np.ndarray) -> np.ndarray:
    """Linear power ratio to dB, floored at DB_FLOOR."""
    return np.maximum(lin_to_db(np.maximum(np.asarray(x, dtype=np.float64), 1e-300)), DB_FLOOR)


def _check_path(path: str | os.PathLike) -> tuple[Path, Path]:
    """A writable ``.rrd`` file path (parent folders are created) and the temporary file beside
    it that the recording is written to (created empty here, which proves the folder writable);
    ValueError otherwise."""
    if not isinstance(path, (str, os.PathLike)):
        raise ValueError(f"path: expected a str or os.PathLike, got {type(path).__name__}")
    p = Path(path)
    if p.suffix != ".rrd":
        raise ValueError(f"path: a Rerun recording file must end in '.rrd', got {str(p)!r}")
    if p.is_dir():
        raise ValueError(f"path: {str(p)!r} is a directory, expected a file name")
    make_folder(p.parent, "path")
    tmp = p.with_name(f".{p.stem}.{os.getpid()}.tmp.rrd")
    try:
        with open(tmp, "wb"):
            pass
    except OSError as err:
        raise ValueError(
            f"path: cannot write in the folder {str(p.parent)!r}: {err.strerror or err}"
        ) from err
    return p, tmp


def _resolve_policy(policy: Any, env: Any, base: MAISACEnv, seed: int | None) -> Callable:
    """The policy as a callable obs -> action."""
    if isinstance(policy, str):
        if policy == "heuristic":
            return lambda obs: base.heuristic_action()
        if policy == "random":
            env.action_space.seed(seed)
            return lambda obs: env.action_space.sample()
        raise ValueError(f"policy: expected one of {POLICIES} or a callable, got {policy!r}")
    if not callable(policy):
        raise ValueError(
            f"policy: expected one of {POLICIES} or a callable obs -> action, "
            f"got {type(policy).__name__}"
        )
    return policy


def _blueprint() -> rrb.Blueprint:
    """Default layout: the 3-D scene on the left, the time series stacked on the right."""
    series = [
        rrb.TimeSeriesView(origin="metrics", name="sum rate (Mbit/s)"),
        rrb.TimeSeriesView(origin="sinr/users", name="user SINR (dB)"),
        rrb.TimeSeriesView(origin="sinr/targets", name="sensing SINR (dB) vs threshold"),
        rrb.TimeSeriesView(origin="penalties", name="penalties"),
        rrb.TimeSeriesView(origin="antennas", name="antenna positions (m)"),
    ]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="world", name="scene"),
            rrb.Vertical(*series),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )


def _log_static(rec: rr.RecordingStream, base: MAISACEnv) -> None:
    """Coordinates, flight box, config and series styles (timeless)."""
    cfg = base.config
    N, M, Kc, Ks = cfg.n_uav, cfg.n_antennas, cfg.k_users, cfg.k_targets
    A = cfg.area_m
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    rec.log(
        "world/flight_box",
        rr.Boxes3D(
            mins=[[0.0, 0.0, cfg.z_min_m]],
            sizes=[[A, A, cfg.z_max_m - cfg.z_min_m]],
            colors=[_GREY],
            radii=A / 1000,
        ),
        static=True,
    )
    rec.log(
        "config",
        rr.TextDocument(json.dumps(cfg.to_dict(), indent=2, sort_keys=True, default=str)),
        static=True,
    )
    style = lambda path, name, color=None: rec.log(  # noqa: E731
        path, rr.SeriesLines(names=name, colors=color), static=True
    )
    style("metrics/sum_rate_mbps", "sum rate (Mbit/s)")
    style("reward/reward", "reward")
    style("reward/spectral_efficiency", "spectral efficiency (bit/s/Hz)")
    style("penalties/sensing", "sensing penalty")
    style("penalties/collisions", "UAV pairs closer than D_0")
    style("sinr/targets/threshold", f"threshold ({cfg.gamma_thr_db:g} dB)", _GREY)
    for k in range(Kc):
        style(f"sinr/users/u{k}", f"user {k}")
        style(f"beam_gain/users/u{k}", f"user {k}")
    for k in range(Ks):
        style(f"sinr/targets/t{k}", f"target {k}")
        style(f"beam_gain/targets/t{k}", f"target {k}")
    for n in range(N):
        for m in range(M):
            style(f"antennas/uav{n}/m{m}", f"UAV {n} antenna {m}", _uav_colors(n))


def _slot_beams(base: MAISACEnv, action) -> tuple[torch.Tensor, torch.Tensor]:
    """The unit beam each entity gets from ``action`` in the current slot, and its UAV.

    Call before ``step``: the beams are the environment's own (`SlotPhysics.evaluate`,
    read-only), on the association of the slot the action is for. The action is clipped to
    [-1, 1] first, as ``step`` does.
    Returns w [N, E, M] complex (E = K_s + K_c, targets then users) and serving [E] long.
    """
    core = base.core
    state, physics = core.state, core.physics
    a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
    a = torch.as_tensor(a, dtype=core.dtype, device=core.device)[None]
    _, ant, beams, logits = core.layout.split(a)
    with torch.no_grad():
        r = physics.antenna_positions(state, ant)
        w = physics.evaluate(state, r, beams, logits).beams  # [1, N, E, M]
    return w[0], state.alpha[0].argmax(0)  # alpha [1, N, E]


def _beam_gains(
    w: torch.Tensor, serving: torch.Tensor, cos_all: torch.Tensor, r: np.ndarray, wavelength: float
) -> np.ndarray:
    """G/M = |a_{n,e}(r_n)^H w_{n,e}|^2 / M of each entity e's beam from its UAV n, [E].

    ``w`` [N, E, M] and ``serving`` [E] from `_slot_beams`, ``cos_all`` [N, E] the slot's
    steering cosines, ``r`` [N, M] the antenna positions the step used (``info``).
    """
    r_t = torch.as_tensor(r, dtype=cos_all.dtype, device=cos_all.device)
    steer = steering_vector(r_t, cos_all, wavelength)  # [N, E, M], eq. (6)
    g = (steer.conj() * w).sum(-1).abs().square()  # [N, E]: |a^H w|^2
    M = r_t.shape[-1]
    return (g.gather(0, serving[None]).squeeze(0) / M).cpu().numpy()


def record_episode(
    env: MAISACEnv,
    policy: Callable[[np.ndarray], np.ndarray] | str,
    path: str | os.PathLike,
    *,
    seed: int | None = None,
    max_slots: int | None = None,
    spawn: bool = False,
    application_id: str = "maisac",
    flight: Callable[[Any], Any] | None = None,
) -> dict[str, Any]:
    """Run one episode of ``env`` under ``policy`` and log it to the Rerun file ``path``.

    Inputs
        env : `MAISACEnv` (or a Gymnasium wrapper of one, e.g. from ``gym.make``); it is reset
            with ``seed`` and stepped through the wrapper.
        policy : callable obs [obs_size] -> action [action_size], or ``"heuristic"``
            (`MAISACEnv.heuristic_action`) or ``"random"`` (``env.action_space.sample()``, its
            generator seeded with ``seed``).
        path : the ``.rrd`` file to write (overwritten; missing parent folders are created).
        seed : reset seed (None: unseeded).
        max_slots : stop after this many slots (None: the whole episode, ``episode_slots``).
        spawn : also start a Rerun viewer and stream the recording to it (needs a display).
        application_id : Rerun application id of the recording.
        flight : None (the action's velocity flies the UAVs), or a callable of the environment's
            `maisac.env.ScenarioCore` giving the positions [1, N, 3] to fly to each slot (e.g. a
            `maisac.planner.FlightPlanner`'s ``plan``; the episode is then stepped through the
            unwrapped environment's ``step(action, uav_next=...)``).
    Returns
        summary : dict with ``slots`` (slots logged), ``mean_sum_rate_mbps``,
            ``sensing_satisfaction`` (fraction of (slot, target) pairs with Gamma >= Gamma_thr,
            `maisac.sensing.sensing_ok_fraction`: 1 without targets), ``mean_reward``,
            ``total_reward``, ``collisions`` (summed over slots), ``scheme``, ``seed`` and
            ``path``.

    Raises ``ValueError`` for an env that is not a single `MAISACEnv`, an unknown policy name, a
    path that is not a writable ``.rrd`` file name, or a bad ``max_slots``, before anything is
    written; and for a policy action of the wrong shape. The episode is written to a temporary
    file beside ``path`` and renamed to it at the end, so an episode that fails (any error, an
    interrupt) leaves no partial file and an earlier file at ``path`` as it was. Entity paths and
    units: see the module docstring.
    """
    base = getattr(env, "unwrapped", env)
    if not isinstance(base, MAISACEnv):
        raise ValueError(
            f"env: expected a single MAISACEnv (or a wrapper of one), got {type(base).__name__}"
        )
    if max_slots is not None and (
        isinstance(max_slots, bool) or not isinstance(max_slots, int) or max_slots < 1
    ):
        raise ValueError(f"max_slots: expected a positive int or None, got {max_slots!r}")
    act = _resolve_policy(policy, env, base, seed)
    p, tmp = _check_path(path)
    cfg = base.config
    T = cfg.episode_slots if max_slots is None else min(max_slots, cfg.episode_slots)
    try:
        summary = _record(env, base, act, p, tmp, T, seed, spawn, application_id, flight)
    except BaseException:
        tmp.unlink(missing_ok=True)  # a failed recording leaves no file behind
        raise
    os.replace(tmp, p)
    return summary


def _record(env, base, act, p, tmp, T, seed, spawn, application_id, flight) -> dict[str, Any]:
    """`record_episode`'s episode, logged to the file ``tmp`` (renamed to ``p`` after)."""
    cfg = base.config
    rec = rr.RecordingStream(application_id)
    sinks: list[Any] = [rr.FileSink(str(tmp))]
    if spawn:
        rec.spawn(connect=False)
        sinks.append(rr.GrpcSink())
    rec.set_sinks(*sinks, default_blueprint=_blueprint())

    rates, rewards, ok_all, collisions = [], [], [], 0
    try:
        _log_static(rec, base)
        obs, _ = env.reset(seed=seed)
        core = base.core
        trail: list[np.ndarray] = []
        for t in range(T):
            # The state the action of slot t is taken in.
            state = core.state
            uav = state.uav_pos[0].cpu().numpy().copy()
            users = state.user_pos[0].cpu().numpy().copy()
            targets = state.target_pos[0].cpu().numpy().copy()
            axis = state.axis[0].cpu().numpy().copy()
            centroids = state.assoc.centroid_of_uav[0].cpu().numpy().copy()
            reclustered = bool(state.assoc.reclustered)
            ent = torch.cat([state.target_pos, state.user_pos], dim=-2)
            cos_all = cos_steering(state.axis, state.uav_pos, ent)[0]  # [N, E]
            trail.append(uav)

            action = act(obs)
            shape = np.shape(action)
            if shape != env.action_space.shape:
                raise ValueError(
                    f"policy: returned an action of shape {shape} at slot {t}; the environment "
                    f"takes {env.action_space.shape}"
                )
            w, serving_t = _slot_beams(base, action)  # before step: it moves the association on
            if flight is None:
                obs, reward, _, truncated, info = env.step(action)
            else:
                obs, reward, _, truncated, info = base.step(action, uav_next=flight(core)[0])
            r = info["antenna_positions"]
            gain = _beam_gains(w, serving_t, cos_all, r, cfg.wavelength_m)
            serving = serving_t.cpu().numpy()

            rec.set_time("slot", sequence=t)
            _log_scene(rec, cfg, uav, users, targets, axis, centroids, trail, info, gain, serving)
            _log_series(rec, cfg, reward, info, gain)
            if reclustered:
                rec.log("events", rr.TextLog(f"slot {t}: re-clustered (HDBSCAN)", level="INFO"))
            if info["collisions"] > 0:
                rec.log(
                    "events",
                    rr.TextLog(
                        f"slot {t}: {int(info['collisions'])} UAV pair(s) closer than D_0",
                        level="WARN",
                    ),
                )
            rates.append(float(info["sum_rate_mbps"]))
            rewards.append(float(reward))
            ok_all.append(np.asarray(info["sensing_ok"], dtype=bool))
            collisions += int(info["collisions"])
            if truncated:
                break
    finally:
        rec.flush()
        rec.disconnect()

    ok = np.concatenate(ok_all)
    return {
        "slots": len(rates),
        "mean_sum_rate_mbps": float(np.mean(rates)),
        "sensing_satisfaction": sensing_ok_fraction(ok.sum(), ok.size),
        "mean_reward": float(np.mean(rewards)),
        "total_reward": float(np.sum(rewards)),
        "collisions": collisions,
        "scheme": cfg.scheme,
        "seed": seed,
        "path": str(p),
    }


def _log_scene(rec, cfg, uav, users, targets, axis, centroids, trail, info, gain, serving):
    """The 3-D scene of one slot (module docstring table, ``world/...``)."""
    N, Ks = cfg.n_uav, cfg.k_targets
    A = cfg.area_m
    uav_rgb = _uav_colors(np.arange(N))
    rec.log(
        "world/uavs",
        rr.Points3D(uav, radii=A / 80, colors=uav_rgb, labels=[f"UAV {n}" for n in range(N)]),
    )
    rec.log(
        "world/trails",
        rr.LineStrips3D(np.stack(trail, axis=1), radii=A / 800, colors=uav_rgb),
    )
    su = np.asarray(info["serving_user"], dtype=np.int64)
    rec.log(
        "world/users",
        rr.Points3D(
            users, radii=A / 120, colors=_uav_colors(su), labels=[f"u{k}" for k in range(len(su))]
        ),
    )
    tx = np.asarray(info["serving_target"], dtype=np.int64)
    rx = np.asarray(info["receiver"], dtype=np.int64)
    rec.log(
        "world/targets",
        rr.Boxes3D(
            centers=targets,
            half_sizes=np.full((Ks, 3), A / 100),
            colors=_uav_colors(tx),
            labels=[f"t{k}" for k in range(Ks)],
            fill_mode="solid",
        ),
    )
    has = np.all(np.isfinite(centroids), axis=-1)
    rec.log(
        "world/centroids",
        rr.Points3D(
            centroids[has],
            radii=A / 150,
            colors=uav_rgb[has],
            labels=[f"mu {n}" for n in np.flatnonzero(has)],
        ),
    )
    rec.log(
        "world/array_axis",
        rr.Arrows3D(origins=uav, vectors=axis * (A / 15), colors=uav_rgb, radii=A / 600),
    )
    ent = np.concatenate([targets, users], axis=0)  # [E, 3], targets then users
    vec = (ent - uav[serving]) * gain[:, None]
    rec.log(
        "world/beams",
        rr.Arrows3D(
            origins=uav[serving],
            vectors=vec,
            colors=_uav_colors(serving),
            radii=A / 1000,
        ),
    )
    ok = np.asarray(info["sensing_ok"], dtype=bool)
    strips = np.stack([uav[tx], targets, uav[rx]], axis=1) if Ks else np.zeros((0, 3, 3))
    rec.log(
        "world/bistatic",
        rr.LineStrips3D(
            strips,
            radii=A / 1200,
            colors=np.where(ok[:, None], np.array(_OK), np.array(_NOT_OK)).astype(np.uint8),
            labels=[f"t{k}: UAV {tx[k]} -> UAV {rx[k]}" for k in range(Ks)],
        ),
    )


def _log_series(rec, cfg, reward, info, gain):
    """The time series of one slot (module docstring table)."""
    Ks = cfg.k_targets
    rec.log("metrics/sum_rate_mbps", rr.Scalars(float(info["sum_rate_mbps"])))
    rec.log("reward/reward", rr.Scalars(float(reward)))
    rec.log("reward/spectral_efficiency", rr.Scalars(float(info["spectral_efficiency"])))
    rec.log("penalties/sensing", rr.Scalars(float(info["sensing_penalty"])))
    rec.log("penalties/collisions", rr.Scalars(float(info["collisions"])))
    rec.log("sinr/targets/threshold", rr.Scalars(cfg.gamma_thr_db))
    gain_db = _db(gain)
    for k, v in enumerate(_db(info["user_sinr"])):
        rec.log(f"sinr/users/u{k}", rr.Scalars(float(v)))
        rec.log(f"beam_gain/users/u{k}", rr.Scalars(float(gain_db[Ks + k])))
    for k, v in enumerate(_db(info["sensing_sinr"])):
        rec.log(f"sinr/targets/t{k}", rr.Scalars(float(v)))
        rec.log(f"beam_gain/targets/t{k}", rr.Scalars(float(gain_db[k])))
    for n, row in enumerate(np.asarray(info["antenna_positions"])):
        for m, v in enumerate(row):
            rec.log(f"antennas/uav{n}/m{m}", rr.Scalars(float(v)))
