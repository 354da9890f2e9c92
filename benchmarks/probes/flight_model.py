"""The flight's one-step model (`SlotPhysics.flight_reward`): per slot, and amortised by a network.

1. ``ascent``: the heuristic of ``flight_action='ascent'`` (each slot, ``--steps`` Adam steps at
   ``--lr`` on the one-step model from ``--starts`` starting commands;
   `ScenarioCore.ascent_velocity`) against the default heuristic, on E evaluation episodes
   (seeds 10000 + i, played at once), for every pair of the ``--starts`` and ``--steps`` given,
   with the milliseconds a slot of each (the E episodes' slot, divided by E).
   Variants of the ascent, each a question about its gain and its cost: ``--hold-beams
   wmmse`` (or ``all``) differentiates the one-step model with the WMMSE iterations (or every
   beam) held at their values, as the envelope theorem would allow at a fixed point;
   ``--grad-iters K`` differentiates only the last K WMMSE iterations (the earlier ones'
   precoders enter them as a constant, a Jacobian-free gradient); ``--every K`` runs the
   ascent every K-th slot only and, between, repeats its last u* (``--between hold``) or flies
   the last displacement again (``--between warm``);
   ``--jitter J`` adds a uniform draw in [-J, J] metres a UAV and axis to the flown command
   (is the gain a sub-wavelength effect?).
2. ``amortise``: can a policy network learn that flight offline? The heuristic flies
   ``--train-episodes`` episodes (seeds 0, 1, ...) under ``flight_model_weight=1`` and
   ``flight_residual_scale=1``; an MLP (256 x 256, tanh) from the observation (and, in the
   second fit, the model's gradient at the heuristic's flight, normalised per UAV, as 3N more
   inputs) to the velocity entries is trained by Adam to maximise the stored one-step model
   (``--fit-steps`` steps of 64 rows), then flies the E evaluation episodes.
3. ``geometry``: the same question from the slot's geometry instead of the observation (no
   channel phases: each UAV's offsets to every entity, its centroid and the other UAVs, the
   association, the target receivers, the heuristic's offset, its position and last
   displacement, the ground velocities and t / T; `_geometry_features`). The ascent (1 start)
   flies ``--train-episodes`` episodes (seeds 0, 1, ...), and two MLPs (256 x 256) are fitted on
   the slots: one imitates its u* (mean squared error; the held-out fifth's R^2 is printed), one
   maximises the one-step model (the held-out value beside u = 0's and the ascent's). Each
   flies the E evaluation episodes; ``--rounds-dagger`` R > 0 then adds R DAgger rounds to the
   second: the network flies new training episodes and is refitted on all the slots so far.

    python benchmarks/probes/flight_model.py ascent --steps 10 --lr 0.2
    python benchmarks/probes/flight_model.py ascent --starts 1 2 8 --steps 0 3 10
    python benchmarks/probes/flight_model.py ascent --starts 32 --steps 0 --rounds 1 3 5
    python benchmarks/probes/flight_model.py ascent --starts 2 --hold-beams wmmse all
    python benchmarks/probes/flight_model.py ascent --starts 2 --grad-iters 1 2
    python benchmarks/probes/flight_model.py ascent --starts 2 --every 2 4 --between hold warm
    python benchmarks/probes/flight_model.py ascent --starts 2 --jitter 0.0625 1
    python benchmarks/probes/flight_model.py amortise --train-episodes 20 --fit-steps 3000
    python benchmarks/probes/flight_model.py geometry --train-episodes 20 --fit-steps 3000
"""

from __future__ import annotations

import argparse
import contextlib
import time

import torch

from maisac import channel, readings
from maisac.config import ScenarioConfig
from maisac.env import MAISACEnv, MAISACVectorEnv, ScenarioCore
from maisac.evaluation import evaluate
from maisac.flight import fly
from maisac.nets import mlp
from maisac.planner import play_flight
from maisac.scenario import SlotGeometry


def _line(name: str, rec: dict, t0: float) -> None:
    print(
        f"{name:>38} | {rec['mean_return']:.1f} | {rec['mean_sum_rate_mbps']:.1f} Mbit/s | "
        f"{100 * rec['sensing_ok_frac']:.1f} % | {time.perf_counter() - t0:.0f} s",
        flush=True,
    )


def _heuristic(cfg: ScenarioConfig, episodes: int) -> dict:
    return evaluate(MAISACEnv(cfg), lambda o, e: e.unwrapped.heuristic_action(), episodes)


def _nominal(core):
    """(here, next, offset) of the core's slot: the next slot as the current one shows it, at
    the heuristic's next positions (as `ScenarioCore.ascent_velocity` builds it)."""
    cfg, st = core.cfg, core.state
    g = cfg.guidance_gain if cfg.guided else 0.0
    h = core.heuristic_velocity()
    img = core.imagine(1, knows_draws=False)
    kw = dict(area=cfg.area_m, z_min=cfg.z_min_m, z_max=cfg.z_max_m)
    img.advance(fly(st.uav_pos, h, st.assoc.guidance, v_max=cfg.v_max_m, guidance_gain=g, **kw),
                st.r)  # fmt: skip
    return st.geometry(), img.state.geometry(), cfg.v_max_m * (g * st.assoc.guidance + h)


def _gradient(core, here, nxt, offset) -> torch.Tensor:
    vel = torch.zeros(core.B, core.cfg.n_uav, 3, dtype=torch.float64, requires_grad=True)
    (g,) = torch.autograd.grad(core.physics.flight_reward(here, nxt, offset, vel, 1.0).sum(), vel)
    return (g / (1 + g.norm(dim=-1, keepdim=True))).reshape(core.B, -1).float()


def amortise(args) -> None:
    cfg = ScenarioConfig(flight_residual_scale=1.0, flight_model_weight=1.0)
    t0 = time.perf_counter()
    _line("heuristic", _heuristic(cfg, args.episodes), t0)
    env = MAISACVectorEnv(args.train_episodes, cfg)
    obs, _ = env.reset(seed=0)
    core = env.core
    O, F, M = [], [], []
    for _ in range(cfg.episode_slots):
        F.append(_gradient(core, *_nominal(core)))
        O.append(torch.as_tensor(obs))
        obs, _, _, trunc, info = env.step(env.heuristic_action())
        M.append(torch.as_tensor(info["slot_model"]))
        if trunc.all():
            break
    O, F, M = torch.cat(O), torch.cat(F), torch.cat(M)
    phys, N = core.physics, cfg.n_uav
    G = phys.geometry_size

    def value(rows, vel):
        here = SlotGeometry.unflat(rows[:, :G], cfg)
        nxt = SlotGeometry.unflat(rows[:, G : 2 * G], cfg)
        off = rows[:, 2 * G : 2 * G + 3 * N].reshape(-1, N, 3)
        return phys.flight_reward(here, nxt, off, vel, 1.0) * rows[:, -1]

    for with_grad in (False, True):
        torch.manual_seed(0)
        X = torch.cat([O, F], -1) if with_grad else O
        net = mlp(X.shape[1], (256, 256), 3 * N)
        opt = torch.optim.Adam(net.parameters(), lr=3e-4)
        gen = torch.Generator().manual_seed(0)
        for _ in range(args.fit_steps):
            idx = torch.randint(0, X.shape[0], (64,), generator=gen)
            loss = -value(M[idx], torch.tanh(net(X[idx])).double().view(-1, N, 3)).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
        net.eval()

        def flight(core, net=net, with_grad=with_grad):
            here, nxt, offset = _nominal(core)
            x = torch.as_tensor(core.observation())
            if with_grad:
                x = torch.cat([x, _gradient(core, here, nxt, offset)], -1)
            with torch.no_grad():
                vel = torch.tanh(net(x)).double().view(-1, N, 3)
            c = core.cfg
            return fly(core.state.uav_pos, offset / c.v_max_m + vel, torch.zeros_like(vel),
                       v_max=c.v_max_m, guidance_gain=0.0, area=c.area_m, z_min=c.z_min_m,
                       z_max=c.z_max_m)  # fmt: skip

        rec = play_flight(cfg, flight, args.episodes, 10_000)
        name = "network, observation + gradient" if with_grad else "network, observation"
        _line(f"{name} ({X.shape[0]} states)", rec, t0)


def _heuristic_offset(core) -> torch.Tensor:
    """[B, N, 3] the heuristic's command in units of V: g F + its velocity (the offset the
    ascent's u* is added to, as `ScenarioCore.ascent_velocity` builds it)."""
    cfg = core.cfg
    g = cfg.guidance_gain if cfg.guided else 0.0
    return g * core.state.assoc.guidance + core.heuristic_velocity()


@contextlib.contextmanager
def _ascent_replaced(velocity):
    """`ScenarioCore.ascent_velocity` replaced by ``velocity(core)`` for the block (the
    original is restored even if the block raises)."""
    ascent = ScenarioCore.ascent_velocity
    ScenarioCore.ascent_velocity = velocity
    try:
        yield
    finally:
        ScenarioCore.ascent_velocity = ascent


@contextlib.contextmanager
def _variant(
    hold_beams: str = "none",
    every: int = 1,
    between: str = "hold",
    jitter: float = 0.0,
    grad_iters: int = 0,
):
    """`ScenarioCore.ascent_velocity` (and, for ``hold_beams`` and ``grad_iters``, the WMMSE
    reading's beams) changed as the ``ascent`` mode's variants say, for the duration of the
    block."""
    ascent, decode, wmmse = ScenarioCore.ascent_velocity, readings.WmmseBeams.decode, None
    gen = torch.Generator().manual_seed(0)

    def held(fn):
        def call(*a, **k):
            if not torch.is_grad_enabled():
                return fn(*a, **k)
            with torch.no_grad():
                return fn(*a, **k)

        return call

    def velocity(core):
        if every > 1 and core.t % every and getattr(core, "_probe_u", None) is not None:
            if between == "hold":
                u = core._probe_u
            else:  # the last displacement again, relative to this slot's heuristic offset
                u = (core._last_flown - _heuristic_offset(core)).clamp(-0.9, 0.9)
        else:
            u = core._probe_u = ascent(core)
        if jitter > 0:
            u = u + (2 * torch.rand(u.shape, generator=gen, dtype=u.dtype) - 1) * (
                jitter / core.cfg.v_max_m
            )
        return u

    if hold_beams == "all":
        readings.WmmseBeams.decode = held(decode)
    elif hold_beams == "wmmse":
        wmmse = readings.wmmse_beams
        readings.wmmse_beams = held(wmmse)
    elif grad_iters > 0:
        wmmse = readings.wmmse_beams
        readings.wmmse_beams = _last_iters_differentiated(wmmse, grad_iters)
    try:
        with _ascent_replaced(velocity):
            yield
    finally:
        readings.WmmseBeams.decode = decode
        if wmmse is not None:
            readings.wmmse_beams = wmmse


def _last_iters_differentiated(wmmse, k: int):
    """``wmmse`` (`channel.wmmse_beams`) with only its last ``k`` iterations in the autograd
    graph: the earlier ones run without it, and their precoders enter the last ``k`` as a
    constant (the "Jacobian-free" gradient of a fixed-point iteration). The same value; a
    cheaper, approximate gradient in the channel."""

    def call(h, v0, assoc, budget, weight, noise, iters, newton=1):
        if not torch.is_grad_enabled() or iters <= k:
            return wmmse(h, v0, assoc, budget, weight, noise, iters, newton)
        with torch.no_grad():
            setup = channel._WmmseSetup.of(h, assoc, budget, noise)
            v = v0 * assoc.to(v0.real.dtype).unsqueeze(-1)
            for _ in range(iters - k):
                v = channel._wmmse_scaled_step(setup, v, weight, newton)
        return wmmse(h, v, assoc, budget, weight, noise, k, newton)

    return call


def _geometry_features(core) -> torch.Tensor:
    """[B, F] float32: the slot's geometry without channel phases (the ``geometry`` mode's
    input): per UAV its offsets to every entity (targets then users) / 100 m, the association,
    which targets it receives, its centroid's offset and the other UAVs' / 100 m, the
    heuristic's offset (units of V) and its position scaled to the flight box; then every UAV's
    last displacement / V, the ground velocities / 10 m/s and t / T."""
    st, cfg = core.state, core.cfg
    uav = st.uav_pos
    B, N, _ = uav.shape
    ents = torch.cat([st.target_pos, st.user_pos], 1)
    rel = (ents[:, None] - uav[:, :, None]) / 100.0
    rx = torch.nn.functional.one_hot(st.receivers(), N).to(uav.dtype).transpose(1, 2)
    centroid = torch.nan_to_num(st.assoc.centroid_of_uav - uav) / 100.0
    others = (uav[:, None] - uav[:, :, None]) / 100.0
    offset = _heuristic_offset(core)
    mid = uav.new_tensor([cfg.area_m / 2, cfg.area_m / 2, (cfg.z_min_m + cfg.z_max_m) / 2])
    half = uav.new_tensor([cfg.area_m / 2, cfg.area_m / 2, (cfg.z_max_m - cfg.z_min_m) / 2])
    per = [rel.flatten(2), st.alpha.to(uav.dtype), rx, centroid, others.flatten(2), offset]
    per = torch.cat([*per, (uav - mid) / half], -1)
    last = core._last_flown if core._last_flown is not None else torch.zeros_like(uav)
    t = torch.full((B, 1), st.t / cfg.episode_slots, dtype=uav.dtype)
    vel = st.ground_vel.flatten(1) / 10.0
    return torch.cat([per.flatten(1), last.flatten(1), vel, t], -1).float()


def _geometry_rows(cfg, episodes: int, seed: int, net=None) -> list[torch.Tensor]:
    """(features, here, next, offset, flown u) of every slot of ``episodes`` episodes (seeds
    ``seed``, ``seed`` + 1, ...) under the heuristic's slot decisions, the ascent's u* flown
    (``net`` None) or the network's."""
    rows = []
    ascent = ScenarioCore.ascent_velocity

    def velocity(core):
        x = _geometry_features(core)
        here, nxt, offset = _nominal(core)
        if net is None:
            u = ascent(core)
        else:
            with torch.no_grad():
                u = torch.tanh(net(x)).double().view(x.shape[0], -1, 3)
        rows.append((x, here.flat(), nxt.flat(), offset.flatten(1), u.flatten(1)))
        return u

    with _ascent_replaced(velocity):
        env = MAISACVectorEnv(episodes, cfg)
        env.reset(seed=seed)
        for _ in range(cfg.episode_slots):
            *_, trunc, _ = env.step(env.heuristic_action())
            if trunc.all():
                break
    return [torch.cat([r[i] for r in rows]) for i in range(5)]


def geometry(args) -> None:
    cfg = ScenarioConfig(flight_action="ascent", flight_ascent_starts=1)
    t0 = time.perf_counter()
    _line("heuristic", _heuristic(ScenarioConfig(), args.episodes), t0)
    _line("ascent, 1 start, 10 steps", _heuristic(cfg, args.episodes), t0)
    phys, N = MAISACVectorEnv(1, cfg).core.physics, cfg.n_uav

    def value(H, Nx, O, u):
        here, nxt = SlotGeometry.unflat(H, cfg), SlotGeometry.unflat(Nx, cfg)
        return phys.flight_reward(here, nxt, O.view(-1, N, 3), u, 1.0, scale=1.0)

    def fit(data, imitate: bool, seed: int):
        X, H, Nx, O, U = data
        gen = torch.Generator().manual_seed(seed)
        torch.manual_seed(seed)
        perm = torch.randperm(X.shape[0], generator=gen)
        hold, train = perm[: X.shape[0] // 5], perm[X.shape[0] // 5 :]
        mu, sd = X[train].mean(0), X[train].std(0) + 1e-3
        body = mlp(X.shape[1], (256, 256), 3 * N)
        opt = torch.optim.Adam(body.parameters(), lr=1e-3 if imitate else 3e-4)

        def net(x):
            return body((x - mu) / sd)

        rows = 256 if imitate else 64
        for _ in range(args.fit_steps):
            i = train[torch.randint(0, train.shape[0], (rows,), generator=gen)]
            u = torch.tanh(net(X[i]))
            if imitate:
                loss = (u - U[i].float()).pow(2).mean()
            else:
                loss = -value(H[i], Nx[i], O[i], u.double().view(-1, N, 3)).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
        with torch.no_grad():
            u = torch.tanh(net(X[hold]))
            if imitate:
                err = (u - U[hold].float()).pow(2).mean()
                note = f"held-out R^2 {1 - (err / U[hold].float().var(0).mean()).item():.3f}"
            else:
                w = u.double().view(-1, N, 3)
                v = [value(H[hold], Nx[hold], O[hold], x).mean().item()
                     for x in (w, torch.zeros_like(w), U[hold].view(-1, N, 3))]  # fmt: skip
                note = f"held-out one-step value {v[0]:.2f} (u = 0: {v[1]:.2f}, flown: {v[2]:.2f})"
        return net, note

    data = _geometry_rows(cfg, args.train_episodes, 0)
    for imitate in (True, False):
        for rnd in range(1 if imitate else args.dagger + 1):
            net, note = fit(data, imitate, rnd)

            def velocity(core, net=net):
                with torch.no_grad():
                    x = _geometry_features(core)
                    return torch.tanh(net(x)).double().view(x.shape[0], -1, 3)

            with _ascent_replaced(velocity):
                rec = _heuristic(cfg, args.episodes)
            name = "imitates u*" if imitate else f"maximises the model, round {rnd}"
            _line(f"network, {name} ({data[0].shape[0]} slots; {note})", rec, t0)
            if not imitate and rnd < args.dagger:
                new = _geometry_rows(cfg, args.train_episodes, 1000 * (rnd + 1), net)
                data = [torch.cat([a, b]) for a, b in zip(data, new, strict=True)]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("mode", choices=("ascent", "amortise", "geometry"))
    p.add_argument("--episodes", type=int, default=10, help="evaluation episodes (10)")
    p.add_argument(
        "--steps", type=int, nargs="+", default=[10], help="ascent: Adam steps a slot (10)"
    )
    p.add_argument(
        "--starts", type=int, nargs="+", default=[1], help="ascent: starting commands (1)"
    )
    p.add_argument(
        "--rounds", type=int, nargs="+", default=[1], help="ascent: rounds of the design (1)"
    )
    p.add_argument("--lr", type=float, default=0.2, help="ascent: Adam's learning rate (0.2)")
    p.add_argument(
        "--hold-beams",
        nargs="+",
        default=["none"],
        choices=("none", "wmmse", "all"),
        help="ascent: beams held in the gradient (none)",
    )
    p.add_argument(
        "--grad-iters",
        type=int,
        nargs="+",
        default=[0],
        help="ascent: only the last K WMMSE iterations in the gradient (0: all)",
    )
    p.add_argument("--every", type=int, nargs="+", default=[1], help="ascent: every K-th slot (1)")
    p.add_argument(
        "--between",
        nargs="+",
        default=["hold"],
        choices=("hold", "warm"),
        help="ascent: between ascents, u* held or the last displacement (hold)",
    )
    p.add_argument(
        "--jitter", type=float, nargs="+", default=[0.0], help="ascent: +-J m on the command (0)"
    )
    p.add_argument("--rounds-dagger", dest="dagger", type=int, default=0,
                   help="geometry: DAgger rounds of the maximising network (0)")  # fmt: skip
    p.add_argument("--train-episodes", type=int, default=20, help="amortise: episodes (20)")
    p.add_argument("--fit-steps", type=int, default=3000, help="amortise: Adam steps (3000)")
    args = p.parse_args()
    torch.set_num_threads(1)
    print(f"{'flight':>38} | return | sum rate | sensing | elapsed")
    if args.mode == "ascent":
        t0 = time.perf_counter()
        _line("heuristic", _heuristic(ScenarioConfig(), args.episodes), t0)
        cfgs = {
            (k, n, r): ScenarioConfig(
                flight_action="ascent",
                flight_ascent_steps=n,
                flight_ascent_lr=args.lr,
                flight_ascent_starts=k,
                flight_ascent_rounds=r,
            )
            for k in args.starts
            for n in args.steps
            for r in args.rounds
        }  # every setting validated before any is played
        variants = [
            (hold, every, between, jitter, gi)
            for hold in args.hold_beams
            for gi in (args.grad_iters if hold == "none" else [0])
            for every in args.every
            for between in (args.between if every > 1 else ["hold"])
            for jitter in args.jitter
        ]
        for (k, n, r), cfg in cfgs.items():
            for hold, every, between, jitter, gi in variants:
                t1 = time.perf_counter()
                with _variant(hold, every, between, jitter, gi):
                    rec = _heuristic(cfg, args.episodes)
                ms = 1e3 * (time.perf_counter() - t1) / (args.episodes * cfg.episode_slots)
                label = f"{k} starts, {n} steps" + (f", {r} rounds" if r > 1 else "")
                label += f", beams held: {hold}" if hold != "none" else ""
                label += f", last {gi} WMMSE iterations differentiated" if gi > 0 else ""
                label += f", every {every} ({between})" if every > 1 else ""
                label += f", jitter {jitter:g} m" if jitter > 0 else ""
                _line(f"ascent, {label} ({ms:.1f} ms)", rec, t0)
    elif args.mode == "amortise":
        amortise(args)
    else:
        geometry(args)


if __name__ == "__main__":
    main()
