"""Scenario configuration: the defaults of model.md §1 (paper Table I plus the Readings), validated.

`ScenarioConfig` is an immutable, typed dataclass. Every field is in SI units unless its name says
otherwise (``_dbm``, ``_db``, ``_deg``). Values that follow from the fields (wavelength, beta_0,
kappa^2, watts, noise power, the load cap xi, the HDBSCAN epsilon in metres) are properties, so
they can never disagree with the fields.

A config that cannot be met is refused at construction with a ``ValueError`` that names the field
and the rule it broke (model.md §1, last paragraph).

Unit conversions live here and nowhere else: `db_to_lin`, `lin_to_db`, `dbm_to_watt`,
`watt_to_dbm`. So do the two checks every config of the package makes (this one and the
learners' hyperparameters): `check_rule` and `check_known_fields`.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import numbers
import os
from dataclasses import dataclass, fields
from typing import Any

SPEED_OF_LIGHT = 3.0e8
"""Speed of light, m/s, rounded as Table I rounds it (lambda = c / 2.4 GHz = 0.125 m exactly)."""

SCHEMES = ("proposed", "scheme1", "scheme2", "scheme3", "scheme4")
"""The five schemes of model.md §8 (paper Section IV)."""

USER_LAYOUTS = ("hotspots", "uniform")

COMPENSATIONS = ("level", "body_normal")
"""How `antenna.array_axis` levels the array (eq. 5; docs/model.md, array compensation): "level"
(the default Reading, the ground projection of R v) or "body_normal" (the literal rotation by mu
about the body normal). `ScenarioConfig.array_compensation` takes one of them."""

BEAM_ACTIONS = ("wmmse", "slnr", "absolute")
"""Meanings of the action's beam entries (`ScenarioConfig.beam_action`)."""

ANTENNA_ACTIONS = ("fixed", "candidates", "positions", "aperture")
"""Meanings of the action's antenna entries (`ScenarioConfig.antenna_action`)."""

FLIGHT_ACTIONS = ("absolute", "residual", "ascent")
"""Meanings of the action's velocity entries (`ScenarioConfig.flight_action`)."""

FLIGHT_MODEL_MODES = ("add", "replace")
"""How the flight's one-step model meets the critics (`ScenarioConfig.flight_model_mode`)."""

POWER_ACTIONS = ("entity", "slot")
"""Where the action's power logits live (`ScenarioConfig.power_action`)."""

OBSERVATION_FEATURES = ("sinr", "none")
"""What the observation adds to the state (18) (`ScenarioConfig.observation_features`)."""


CHOICES: dict[str, tuple[str, ...]] = {
    "scheme": SCHEMES,
    "user_layout": USER_LAYOUTS,
    "array_compensation": COMPENSATIONS,
    "beam_action": BEAM_ACTIONS,
    "power_action": POWER_ACTIONS,
    "flight_action": FLIGHT_ACTIONS,
    "antenna_action": ANTENNA_ACTIONS,
    "observation_features": OBSERVATION_FEATURES,
    "flight_model_mode": FLIGHT_MODEL_MODES,
}
"""The string fields and the values each may take (checked once, in `ScenarioConfig`)."""

REMOVED_CHOICES: dict[str, dict[str, str]] = {
    "beam_action": {
        "mr_residual": "the maximum-ratio residual beams (measured, not adopted; issue 29)"
    },
}
"""Values a string field once took and no longer does, with what they were: refused with a
message that says they were removed, by `ScenarioConfig` and so by `ScenarioConfig.from_saved`."""

REMOVED_FIELDS: dict[str, tuple[Any, str]] = {
    "f2": (None, "the speed-violation penalty, which never fired (the flight map clips to V)"),
    "power_logit_scale": (1.0, "the power logits' scale (the logits are the action's entries)"),
    "extra": (dict, "free-form notes saved with the config"),
}
"""Fields a saved run may hold that the config no longer has (issue 29), with the value under
which dropping them changes nothing (None: any value; a type: any value of it) and what they
were. `ScenarioConfig.from_saved` drops them at that value and refuses a run saved with any
other, naming the field."""

SAVED_BEFORE: dict[str, Any] = {"observation_features": "none"}
"""What a run saved before a field existed did, for the fields whose default differs from it
(`ScenarioConfig.from_saved`): runs before ``observation_features`` observed the state (18)
alone."""


def db_to_lin(x_db):
    """Decibels to a linear power ratio, 10^(x/10). Works on floats, numpy arrays and tensors."""
    return 10.0 ** (x_db / 10.0)


def lin_to_db(x):
    """Linear power ratio to decibels, 10 log10(x). Works on floats and numpy arrays."""
    if isinstance(x, (int, float)):
        return 10.0 * math.log10(x) if x > 0 else -math.inf
    import numpy as np

    with np.errstate(divide="ignore"):
        return 10.0 * np.log10(x)


def dbm_to_watt(x_dbm):
    """dBm to watts: 10^((x - 30)/10)."""
    return 10.0 ** ((x_dbm - 30.0) / 10.0)


def watt_to_dbm(x_w):
    """Watts to dBm: 10 log10(x) + 30."""
    return lin_to_db(x_w) + 30.0


def check_rule(cfg: Any, ok: bool, name: str, rule: str) -> None:
    """Raise ``ValueError`` naming field ``name`` of ``cfg``, the ``rule`` it breaks and its value
    unless ``ok``: the one form of every config's validation message."""
    if not ok:
        raise ValueError(f"{name}: {rule} (got {getattr(cfg, name)!r})")


def check_known_fields(cls: type, keys: Any, what: str = "config") -> None:
    """Raise ``ValueError`` naming the ``keys`` that are not fields of the dataclass ``cls``."""
    unknown = set(keys) - {f.name for f in fields(cls)}
    if unknown:
        raise ValueError(f"unknown {what} field(s): {sorted(unknown)}")


def check_device(device: Any):
    """``torch.device(device)`` if this machine can put a tensor there, else ValueError naming
    it (a name torch does not know, or a CUDA/MPS device on a build or machine without one):
    the check of every ``device`` argument (the simulator's, the learners')."""
    import torch  # (here only: the configs themselves need no torch)

    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError, ValueError) as exc:
        raise ValueError(
            f"device: {device!r} is not a torch device (e.g. cpu, cuda, cuda:1, mps)"
        ) from exc
    if dev.type != "cpu":
        try:
            torch.empty(1, device=dev)
        except Exception as exc:  # AssertionError on a CPU-only build, RuntimeError otherwise
            raise ValueError(f"device: {device!r} is not available here ({exc})") from exc
    return dev


# Fields whose value must be an int (bool is refused explicitly: it is an int subclass).
_INT_FIELDS = {
    "n_uav",
    "k_users",
    "k_targets",
    "n_antennas",
    "user_resample_slots",
    "n_hotspots",
    "episode_slots",
    "recluster_slots",
    "hdbscan_min_cluster_size",
    "hdbscan_min_samples",
    "wmmse_iters",
    "antenna_candidates",
    "antenna_sweeps",
    "flight_ascent_steps",
    "flight_ascent_starts",
    "flight_ascent_rounds",
}
_OPTIONAL_FLOAT_FIELDS = {"noise_psd_dbm_hz", "beta0_db", "kappa2_db"}
_OPTIONAL_INT_FIELDS = {"max_load", "antenna_score_iters"}
_STR_FIELDS = set(CHOICES)


# Physical ranges of the numeric fields: (low, high, unit, why); low is exclusive where the
# name is in _OPEN_LOW. Generous: they hold the paper's values (Table I), every value the tests,
# examples, README and experiments use, and exclude only what overflows or has no physical
# meaning (a 1e4 dB threshold, a carrier of 1e-300 Hz, UAVs that can never be D_0 apart). A
# field of None (the optional ones) is not checked. model.md §1.
RANGES: dict[str, tuple[float, float, str, str]] = {
    "area_m": (10.0, 100_000.0, " m", "a service area 10 m to 100 km wide"),
    "n_uav": (
        2,
        100,
        "",
        ">= 2: bistatic sensing needs a receiver; the paper has 3, more untested",
    ),
    "z_min_m": (0.0, 10_000.0, " m", "above the ground, below 10 km"),
    "z_max_m": (0.0, 10_000.0, " m", "above the ground, below 10 km"),
    "v_max_m": (0.0, 100.0, " m per slot", "up to 100 m/s with 1 s slots"),
    "d0_m": (0.0, 10_000.0, " m", "a separation of at most 10 km"),
    "circle_radius_m": (0.0, 50_000.0, " m", "half the largest area"),
    "circle_height_m": (0.0, 10_000.0, " m", "above the ground, below 10 km"),
    "guidance_gain": (0.0, 10.0, "", "a weight on unit-length guidance forces"),
    "p_max_dbm": (-30.0, 60.0, " dBm", "1 uW to 1 kW"),
    "n_antennas": (1, 256, "", "the paper has 4; larger arrays are untested and slow"),
    "d_off_m": (0.0, 10.0, " m", "an antenna rail at most 20 m long"),
    "d_min_m": (0.0, 10.0, " m", "a spacing of at most 10 m"),
    "carrier_hz": (1e8, 3e11, " Hz", "100 MHz to 300 GHz"),
    "bandwidth_hz": (1e3, 1e10, " Hz", "1 kHz to 10 GHz"),
    "noise_dbm": (-200.0, 0.0, " dBm", "total noise power, thermal noise over 1 Hz is -174 dBm"),
    "noise_psd_dbm_hz": (-230.0, -60.0, " dBm/Hz", "thermal noise at 290 K is -174 dBm/Hz"),
    "beta0_db": (-150.0, 0.0, " dB", "a passive channel's gain at 1 m"),
    "kappa2_db": (-200.0, 0.0, " dB", "a passive bistatic reference gain"),
    "target_rcs_m2": (0.0, 1e5, " m^2", "up to a large ship's"),
    "clutter_rcs_mean_m2": (0.0, 1e5, " m^2", "up to a large ship's"),
    "gamma_thr_db": (-60.0, 60.0, " dB", "a sensing SINR threshold; Fig. 7 sweeps 0-20 dB"),
    "attitude_std_deg": (0.0, 20.0, " degrees", "attitude noise of a flying UAV"),
    "iota_rad": (-2 * math.pi, 2 * math.pi, " rad", "an azimuth"),
    "wmmse_iters": (0, 1000, "", "0 keeps the SLNR beams at the logits' split"),
    "antenna_candidates": (2, 1024, "", "the lambda/2 array and at least one other spacing"),
    "antenna_sweeps": (0, 100, "", "passes over the UAVs"),
    "flight_residual_scale": (0.0, 2.0, "", "at 1 the correction overrides the heuristic"),
    "flight_model_weight": (0.0, 10.0, "", "a weight on the next slot's reward"),
    "flight_ascent_steps": (0, 1000, "", "Adam steps a slot; 0 scores the starts only"),
    "flight_ascent_lr": (0.0, 10.0, "", "a step in units of the command"),
    "flight_ascent_starts": (1, 256, "", "starting commands of the ascent, the heuristic's first"),
    "flight_ascent_rounds": (1, 64, "", "rounds of the starts' design, each around the best"),
    "k_users": (0, 1000, "", "the paper has 9; a step takes about 0.2 s at 1000"),
    "k_targets": (0, 1000, "", "the paper has 3"),
    "user_speed_max": (0.0, 100.0, " m/s", "ground users and vehicles"),
    "user_resample_slots": (1, 1_000_000, "", "slots"),
    "n_hotspots": (1, 1000, "", "hotspots"),
    "hotspot_sigma_m": (0.0, 100_000.0, " m", "at most the largest area"),
    "episode_slots": (1, 1_000_000, "", "slots"),
    "recluster_slots": (1, 1_000_000, "", "slots"),
    "max_load": (1, 10_000, "", "entities per UAV"),
    "antenna_score_iters": (0, 1000, "", "0 scores the layouts with the SLNR beams"),
    "hdbscan_min_cluster_size": (2, 10_000, "", "HDBSCAN needs at least 2"),
    "hdbscan_min_samples": (1, 10_000, "", "entities"),
    "hdbscan_epsilon_frac": (0.0, 1.0, "", "a fraction of the area side"),
    "repulsion_range_factor": (0.0, 100.0, "", "D_rep in units of D_0"),
    "f1": (0.0, 1e4, "", "a reward weight"),
    "f_col": (0.0, 1e4, "", "a reward weight"),
    "sensing_ratio_cap": (0.0, 1e6, "", "a cap on Gamma_thr / Gamma"),
}
_OPEN_LOW = {
    "z_min_m", "z_max_m", "v_max_m", "circle_height_m", "d_off_m", "d_min_m", "target_rcs_m2",
    "flight_residual_scale", "sensing_ratio_cap", "flight_ascent_lr",
}  # fmt: skip


@dataclass(frozen=True)
class ScenarioConfig:
    """The scenario of model.md §1: geometry, radio, mobility, association and reward settings.

    Build with keyword arguments (``ScenarioConfig(n_antennas=8)``), change one field with
    ``cfg.replace(k_users=12)``, and save/load with ``to_dict``/``from_dict`` or
    ``to_json``/``from_json``. Invalid values raise ``ValueError`` naming the field.
    """

    # --- geometry and flight (Table I; Readings: slot = 1 s, D_0) ---
    area_m: float = 500.0
    """Side of the square service area; x, y in [0, area_m] (Table I)."""
    n_uav: int = 3
    """N, number of UAVs (Table I). At least 2: bistatic sensing needs a receiver UAV."""
    z_min_m: float = 80.0
    """Lowest UAV altitude z_min (Table I)."""
    z_max_m: float = 120.0
    """Highest UAV altitude z_max (Table I)."""
    v_max_m: float = 4.0
    """V, largest UAV displacement in one slot (4 m/s with 1 s slots; Table I, eq. 1, 17i)."""
    d0_m: float = 20.0
    """D_0, minimum UAV separation (17h) (Reading)."""
    scheme: str = "proposed"
    """One of SCHEMES (model.md §8): array type, association and trajectory."""
    circle_radius_m: float = 150.0
    """Radius of the fixed circular trajectory of schemes 3 and 4, about the area centre."""
    circle_height_m: float = 100.0
    """Altitude of the fixed circular trajectory of schemes 3 and 4."""
    guidance_gain: float = 0.5
    """g, weight of the clustering guidance F_n in the flight map (model.md §7)."""

    # --- radio (Table I; Readings: noise total, beta_0, kappa^2) ---
    p_max_dbm: float = 30.0
    """P_max, each UAV's transmit power budget (Table I)."""
    n_antennas: int = 4
    """M, antennas per UAV array (Table I)."""
    d_off_m: float = 0.625
    """D_off, largest antenna offset from the array centre (Table I, 17c)."""
    d_min_m: float = 0.0625
    """D_min, smallest spacing between neighbouring antennas (Table I, 17d)."""
    carrier_hz: float = 2.4e9
    """f_c, carrier frequency (Table I); wavelength = c / f_c."""
    bandwidth_hz: float = 20e6
    """B, bandwidth (Table I, eq. 13)."""
    noise_dbm: float = -110.0
    """sigma^2 = sigma_c^2 = sigma_s^2, total noise power (Reading: Table I's '/Hz' is a typo)."""
    noise_psd_dbm_hz: float | None = None
    """If set, noise power = this PSD times B instead of `noise_dbm` (Table I read literally)."""
    beta0_db: float | None = None
    """beta_0, channel gain at 1 m (eq. 7). None: free space, (lambda / 4 pi)^2 (Reading)."""
    kappa2_db: float | None = None
    """kappa^2, bistatic reference gain (eq. 14). None: lambda^2 / (4 pi)^3 (Reading)."""
    target_rcs_m2: float = 10.0
    """epsilon_ks, radar cross-section of every sensing target (Reading)."""
    clutter_rcs_mean_m2: float = 1.0
    """Mean of the exponential (Swerling I) RCS of each clutter user, drawn each slot (Reading)."""
    gamma_thr_db: float = 10.0
    """Gamma_thr, sensing SINR threshold (17b) (Reading; Fig. 7 sweeps 0-20 dB)."""
    attitude_std_deg: float = 3.0
    """Standard deviation of roll, pitch and yaw, each drawn N(0, std^2) every slot (Reading)."""
    iota_rad: float = 0.0
    """iota_n, array azimuth when hovering (eq. 5) (Reading)."""
    array_compensation: str = "level"
    """How eq. (5) levels the array, one of `COMPENSATIONS`: 'level' (the default Reading:
    R v projected on the ground, so the azimuth stays near iota) or 'body_normal' (eq. 5 read
    literally: rotate by mu about the body normal; the azimuth then follows the tilt and is
    nearly random each slot). See `antenna.array_axis`."""
    beam_action: str = "wmmse"
    """Where the beams come from (eq. 19; docs/model.md), one of `BEAM_ACTIONS`. 'wmmse' (the
    default, beyond the paper): the action has no beam entries; each target gets the transmit
    beam that maximises its sensing SINR against the expected clutter
    (`sensing.clutter_aware_beam`) and the power the power logits give it; the users' beams and
    their split of the rest of each UAV's budget come from `wmmse_iters` iterations of weighted-
    MMSE precoding (`channel.wmmse_beams`) from the SLNR beams, each user weighted by its share
    of the logits' split (1 at the equal split). 'slnr': the SLNR user beams
    (`channel.slnr_beams`) at the logits' split, the same target beams. 'absolute' (the paper's
    action): 2M reals per service slot are the beam, normalised to unit norm. See
    `maisac.readings` and model.md §7, §10."""
    wmmse_iters: int = 5
    """Weighted-MMSE iterations of ``beam_action='wmmse'`` (`channel.wmmse_beams`): 5 reach
    about 94 % of the sum of log2(1 + SINR) that 40 give on the heuristic's slots, at about
    5 ms a slot (model.md §10)."""
    power_action: str = "entity"
    """Where the power logits of (19) live, one of `POWER_ACTIONS`. 'entity' (the default,
    beyond the paper): one logit per ground entity, used by whichever UAV serves it. 'slot' (the
    paper's action): one logit per service slot of each UAV, slot i being its i-th entity, so a
    logit's entity changes whenever the association does. Either way each UAV's P_max is split by
    a softmax over the entities it serves. See `maisac.readings.EntityPower`."""

    flight_action: str = "ascent"
    """What the action's velocity (3 per UAV) means, one of `FLIGHT_ACTIONS`. 'ascent' (the
    default, beyond the paper): displacement = clip_norm(V (g F_n + h + u* + s a), V), where h
    is the heuristic's own command (`ScenarioCore.heuristic_velocity`), s =
    `flight_residual_scale`, and u* in [-1, 1]^3 per UAV is what `flight_ascent_steps` Adam
    steps from `flight_ascent_starts` starting commands find on the flight's one-step model
    (the next slot's reward as the current slot shows it: `ScenarioCore.ascent_velocity`), so
    that a zero action flies a computed flight. It needs computed beams (``beam_action``
    'wmmse' or 'slnr') and costs about ten forward and backward passes of the slot a step;
    'residual' is the cheap choice. 'residual' (beyond the paper; the default until
    2026-12-23): displacement = clip_norm(V (g F_n + h + s a), V), so a zero action flies as the
    heuristic does. 'absolute' (the paper's action): displacement = clip_norm(V (g F_n + a), V).
    See model.md §7, §10."""
    flight_residual_scale: float = 0.1
    """s, the weight of the action's correction under ``flight_action='residual'``: at 0.1 (the
    default) a full correction moves a UAV up to 0.4 m per slot away from the heuristic's 4 m
    (0.25, the default until 2026-12-17: 1 m); 1 lets it override the heuristic's command
    entirely. SAC's learned correction earned no more than a random one of the same size, so
    the smaller one bounds what its critic's error costs (model.md §10)."""
    flight_ascent_steps: int = 10
    """Adam steps of ``flight_action='ascent'`` (`maisac.env.ScenarioCore.ascent_velocity`)."""
    flight_ascent_lr: float = 0.2
    """Adam's learning rate of ``flight_action='ascent'``, on the pre-tanh command."""
    flight_ascent_starts: int = 2
    """Starting commands of ``flight_action='ascent'``, searched at once (2, the default since
    2026-12-23; 1 before): u = 0 (the heuristic's flight) first, then the displacement the UAVs
    flew last slot (a warm start),
    then a fixed scrambled Sobol design around it, the same every slot
    (`maisac.env.ScenarioCore.ascent_starts`). The best iterate over all of them is flown."""
    flight_ascent_rounds: int = 1
    """Rounds of ``flight_action='ascent'``'s search: each later round runs the starts' Sobol
    design again around the best command so far, its radius halved
    (`maisac.env.ScenarioCore.refined_starts`); with ``flight_ascent_steps=0`` a derivative-free
    search, a forward pass a round."""
    flight_model_weight: float = 0.0
    """w, the weight of the flight's one-step model in the slot's reward model (beyond the
    paper; model.md §10): above 0, each transition's ``info['slot_model']`` also holds the next
    slot's geometry and the flight map's offset, and `SlotPhysics.slot_model_reward` adds w
    times the next slot's se - sensing penalty at the heuristic's slot decisions, with the UAVs
    where the action's velocity flies them (the next slot's association held), so that a
    learner's policy loss sees the exact gradient of the flight's first consequence. 0 (the
    default): off, the model is the slot's geometry alone."""
    flight_model_mode: str = "add"
    """Under ``flight_model_weight`` > 0, one of `FLIGHT_MODEL_MODES`: 'add' (the critics'
    gradient still drives the velocity entries, and the flight's one-step model adds its own)
    or 'replace' (the model alone, as on the slot's entries: `MAISACEnv.slot_entries` then
    holds the velocity too, and the flight learned is the myopic one that maximises the next
    slot)."""
    antenna_action: str = "candidates"
    """What the action's antenna entries mean (MA schemes), one of `ANTENNA_ACTIONS`.
    'candidates' (the default, beyond the paper): no entries; each slot the MA arrays take the
    best of `antenna_candidates` uniform spacings (the lambda/2 array among them), one for all,
    then `antenna_sweeps` passes UAV by UAV, by the slot's objective at the equal split with the
    beam reading's beams and the clutter at its mean RCS (`readings.CandidateAntennas`), so that
    on that objective MA is never below FA. 'fixed': none; every array holds the lambda/2
    layout. 'positions' (the paper's action): M reals per UAV, each antenna's place through
    `antenna.ma_positions` (17c, 17d). 'aperture': one real per UAV sets the spacing of a
    uniform array, from the fixed lambda/2 array (-1) to the whole segment (+1),
    `antenna.aperture_positions`. Antenna positions learned by SAC through the critic lowered
    the return in every configuration measured. See model.md §3, §10."""
    antenna_candidates: int = 16
    """Uniform spacings each array chooses among under ``antenna_action='candidates'``, from
    lambda/2 to the whole segment (`antenna.aperture_positions` at evenly spaced actions)."""
    antenna_sweeps: int = 0
    """Passes over the UAVs under ``antenna_action='candidates'``, after the common spacing,
    each UAV's spacing chosen with the others held. 0 (the default): the common spacing only,
    1.29x the fixed array's objective on the heuristic's slots, against 1.39x with one pass at
    three times the cost (model.md §10)."""
    antenna_score_iters: int | None = None
    """Weighted-MMSE iterations of the beams with which ``antenna_action='candidates'`` scores
    its layouts (`maisac.scenario.SlotPhysics.layout_score`); the slot then plays its layout
    with the beam reading's own beams. None: `wmmse_iters` (the score's beams are the slot's,
    and the observation's equal-split SINRs come from the score). Fewer iterations make the
    choice cheaper (model.md §10)."""
    observation_features: str = "sinr"
    """What the observation holds beyond the state (18), one of `OBSERVATION_FEATURES`. 'sinr'
    (the default, beyond the paper): also every entity's SINR at the zero action's power split
    (equal power, the reading's beams, the antenna positions the reading then takes, the
    clutter at its mean RCS), in dB / 20: what the coming slot gives each user and target
    before the action moves any power, computed from what (18) already holds. 'none': the
    state (18) alone (the paper's).
    See `maisac.observation.equal_power_sinr_db` and model.md §10."""

    # --- ground entities and mobility (Table I; Readings) ---
    k_users: int = 9
    """K_c, communication users (Table I). 0 is a valid scenario."""
    k_targets: int = 3
    """K_s, sensing targets (Table I). 0 is a valid scenario."""
    user_speed_max: float = 0.8
    """Users' and targets' speeds are uniform in [0, user_speed_max] m/s (Table I)."""
    user_resample_slots: int = 10
    """Speed and heading are redrawn every this many slots (Reading)."""
    user_layout: str = "hotspots"
    """Initial layout: 'hotspots' (Gaussian clusters) or 'uniform' (Reading)."""
    n_hotspots: int = 3
    """Number of Gaussian hotspots for the 'hotspots' layout (Reading)."""
    hotspot_sigma_m: float = 40.0
    """Standard deviation of each hotspot (Reading)."""

    # --- episode and association (Readings; Section IV) ---
    episode_slots: int = 200
    """T, slots per episode (the paper's 'epoch') (Reading)."""
    recluster_slots: int = 10
    """T_c, re-clustering interval of Algorithm 1 (Reading)."""
    max_load: int | None = None
    """xi, most entities (users + targets) one UAV serves. None: ceil((K_c+K_s)/N) + 2 (Reading)."""
    hdbscan_min_cluster_size: int = 2
    """HDBSCAN min_cluster_size (Section IV)."""
    hdbscan_min_samples: int = 2
    """HDBSCAN min_samples (Section IV)."""
    hdbscan_epsilon_frac: float = 0.1
    """HDBSCAN cluster_selection_epsilon as a fraction of the area side (Section IV: ~10 %)."""
    repulsion_range_factor: float = 4.0
    """D_rep = factor * D_0, range of the guidance repulsion between UAVs (model.md §6)."""

    # --- reward (eq. 20; Readings) ---
    f1: float = 1.0
    """f_1, weight of the sensing penalty (eq. 20)."""
    f_col: float = 5.0
    """Penalty per UAV pair closer than D_0 (eq. 20)."""
    sensing_ratio_cap: float = 10.0
    """Cap on Gamma_thr / Gamma_ks in the sensing penalty (Reading)."""

    # ------------------------------------------------------------------ validation
    # Types here; then every string field's choices (CHOICES), every numeric field's physical
    # range (RANGES) and the rules across fields, in `_check_rules`.
    def __post_init__(self) -> None:
        for f in fields(self):
            name = f.name
            value = getattr(self, name)
            if name in _STR_FIELDS:
                if not isinstance(value, str):
                    raise ValueError(f"{name}: must be a str, got {type(value).__name__}")
                continue
            if value is None and (name in _OPTIONAL_FLOAT_FIELDS or name in _OPTIONAL_INT_FIELDS):
                continue
            if isinstance(value, bool):
                raise ValueError(f"{name}: must be a number, got bool {value!r}")
            if isinstance(value, numbers.Integral):
                value = int(value)  # numpy integers from sweeps are fine
                object.__setattr__(self, name, value)
            elif isinstance(value, numbers.Real):
                value = float(value)
                object.__setattr__(self, name, value)
            if name in _INT_FIELDS or name in _OPTIONAL_INT_FIELDS:
                if isinstance(value, float) and value.is_integer():
                    object.__setattr__(self, name, int(value))  # 9.0 from JSON is 9
                    value = int(value)
                if not isinstance(value, int):
                    raise ValueError(
                        f"{name}: must be an int, got {type(value).__name__} {value!r}"
                    )
            else:
                if not isinstance(value, (int, float)):
                    raise ValueError(
                        f"{name}: must be a number, got {type(value).__name__} {value!r}"
                    )
                object.__setattr__(self, name, float(value))
                value = float(value)
                if not math.isfinite(value):
                    raise ValueError(f"{name}: must be finite, got {value!r}")
        self._check_rules()

    def _check_rules(self) -> None:
        """The choices of the string fields (`CHOICES`), the ranges of the numeric ones
        (`RANGES`), then the rules that tie fields together."""
        need = functools.partial(check_rule, self)  # need(ok, name, rule)
        for name, allowed in CHOICES.items():
            value = getattr(self, name)
            gone = REMOVED_CHOICES.get(name, {})
            need(value not in gone, name, f"{value!r} was removed: {gone.get(value)}")
            need(value in allowed, name, f"must be one of {allowed}")
        for name, (low, high, unit, why) in RANGES.items():
            value = getattr(self, name)
            if value is None:
                continue
            lo_ok = value > low if name in _OPEN_LOW else value >= low
            if not (lo_ok and value <= high):
                bracket = "(" if name in _OPEN_LOW else "["
                need(False, name, f"must be in {bracket}{low:g}, {high:g}]{unit} ({why})")
        need(self.z_max_m >= self.z_min_m, "z_max_m", f"must be >= z_min_m = {self.z_min_m}")
        need(
            self.flight_action != "ascent" or self.beam_action in ("wmmse", "slnr"),
            "flight_action",
            "'ascent' (the default) needs beams computed from the slot (beam_action 'wmmse' or "
            f"'slnr'), got beam_action {self.beam_action!r}; set flight_action='residual' (the "
            "heuristic's flight plus the action's correction) or 'absolute' with it",
        )
        need(
            self.flight_model_weight == 0
            or (
                not self.fixed_trajectory
                and self.beam_action in ("wmmse", "slnr")
                and self.flight_action != "ascent"
            ),
            "flight_model_weight",
            "must be 0 on the fixed circle (no flight to model), under beam_action="
            "'absolute' (the next slot's beams are the policy's) and under flight_action="
            f"'ascent' (which computes its own); got scheme {self.scheme!r}, beam_action "
            f"{self.beam_action!r}, flight_action {self.flight_action!r}",
        )
        need(
            2 * self.circle_radius_m <= self.area_m,
            "circle_radius_m",
            f"the circle must fit in the area: 2 * radius <= area_m = {self.area_m}",
        )
        need(
            self.z_min_m <= self.circle_height_m <= self.z_max_m,
            "circle_height_m",
            f"must lie in [z_min_m, z_max_m] = [{self.z_min_m}, {self.z_max_m}]",
        )
        need(
            (self.n_antennas - 1) * self.d_min_m <= 2 * self.d_off_m,
            "d_min_m",
            f"(M - 1) * d_min_m must be <= 2 * d_off_m = {2 * self.d_off_m} with M = "
            f"{self.n_antennas} (17c/17d cannot both hold)",
        )
        need(
            self.xi * self.n_uav >= self.k_users + self.k_targets,
            "max_load",
            f"xi * n_uav = {self.xi} * {self.n_uav} must be >= k_users + k_targets = "
            f"{self.k_users + self.k_targets} (not everyone could be served, 17j)",
        )
        # N UAVs D_0 apart must fit in the area (a grid of ceil(sqrt N) per side does, with
        # spacing area / (ceil(sqrt N) - 1)); beyond it every slot would count collisions
        side = math.ceil(math.sqrt(self.n_uav))
        need(
            self.d0_m <= self.area_m / side,
            "d0_m",
            f"must be <= area_m / ceil(sqrt(n_uav)) = {self.area_m / side:g} m, or the "
            f"{self.n_uav} UAVs could never be D_0 apart",
        )

    # ------------------------------------------------------------------ derived values
    @property
    def wavelength_m(self) -> float:
        """lambda = c / f_c (0.125 m at 2.4 GHz)."""
        return SPEED_OF_LIGHT / self.carrier_hz

    @property
    def beta0(self) -> float:
        """beta_0, linear channel gain at 1 m (eq. 7); free space (lambda / 4 pi)^2 by default."""
        if self.beta0_db is not None:
            return float(db_to_lin(self.beta0_db))
        return (self.wavelength_m / (4.0 * math.pi)) ** 2

    @property
    def kappa2(self) -> float:
        """kappa^2, bistatic reference gain (eq. 14); lambda^2 / (4 pi)^3 by default."""
        if self.kappa2_db is not None:
            return float(db_to_lin(self.kappa2_db))
        return self.wavelength_m**2 / (4.0 * math.pi) ** 3

    @property
    def p_max_w(self) -> float:
        """P_max in watts."""
        return float(dbm_to_watt(self.p_max_dbm))

    @property
    def noise_w(self) -> float:
        """sigma^2 in watts: `noise_dbm`, or `noise_psd_dbm_hz` + 10 log10 B when that is set."""
        if self.noise_psd_dbm_hz is not None:
            return float(dbm_to_watt(self.noise_psd_dbm_hz)) * self.bandwidth_hz
        return float(dbm_to_watt(self.noise_dbm))

    @property
    def gamma_thr(self) -> float:
        """Gamma_thr as a linear ratio."""
        return float(db_to_lin(self.gamma_thr_db))

    @property
    def xi(self) -> int:
        """The load cap xi: `max_load`, or ceil((K_c + K_s) / N) + 2 (Reading)."""
        if self.max_load is not None:
            return self.max_load
        return math.ceil((self.k_users + self.k_targets) / self.n_uav) + 2

    @property
    def hdbscan_epsilon_m(self) -> float:
        """HDBSCAN cluster_selection_epsilon in metres (10 % of the side: 50 m)."""
        return self.hdbscan_epsilon_frac * self.area_m

    @property
    def repulsion_range_m(self) -> float:
        """D_rep = repulsion_range_factor * D_0 (model.md §6)."""
        return self.repulsion_range_factor * self.d0_m

    @property
    def uses_ma(self) -> bool:
        """True when the scheme has movable antennas (proposed, schemes 1 and 3)."""
        return self.scheme in ("proposed", "scheme1", "scheme3")

    @property
    def uses_clustering(self) -> bool:
        """True when association is HDBSCAN-based (proposed, schemes 3 and 4)."""
        return self.scheme in ("proposed", "scheme3", "scheme4")

    @property
    def fixed_trajectory(self) -> bool:
        """True when the UAVs fly the fixed circle (schemes 3 and 4)."""
        return self.scheme in ("scheme3", "scheme4")

    @property
    def guided(self) -> bool:
        """True when clustering guidance steers the flight (proposed only: learned + clustering)."""
        return self.uses_clustering and not self.fixed_trajectory

    # ------------------------------------------------------------------ round trips
    def replace(self, **changes: Any) -> ScenarioConfig:
        """A copy with some fields changed (validated like any new config)."""
        check_known_fields(type(self), changes)
        return dataclasses.replace(self, **changes)

    def with_beams(self, beam_action: str) -> ScenarioConfig:
        """A copy with ``beam_action`` changed; where the new beams are the action's own
        ('absolute', the paper's) and the flight is 'ascent' (which needs beams computed from
        the slot), the flight becomes 'residual', the heuristic's flight with the action's
        correction. The one place that rule lives (the maximum-ratio heuristic, the optimiser's
        paper search)."""
        flight = self.flight_action
        if beam_action == "absolute" and flight == "ascent":
            flight = "residual"
        return self.replace(beam_action=beam_action, flight_action=flight)

    def to_dict(self) -> dict[str, Any]:
        """A plain dict of the fields (JSON-serialisable)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ScenarioConfig:
        """Build from a dict; unknown keys raise ``ValueError`` naming them."""
        if not isinstance(data, dict):
            raise ValueError(f"config: expected a dict, got {type(data).__name__}")
        check_known_fields(cls, data)
        return cls(**data)

    @classmethod
    def from_saved(cls, data: dict[str, Any]) -> ScenarioConfig:
        """`from_dict` for a scenario that a run saved (run.json, a checkpoint): a run saves every
        field, so a missing one was added later, and takes its value of before the field where
        it changed what a run does (`SAVED_BEFORE`); any other takes its default. A field that
        was removed since (`REMOVED_FIELDS`) is dropped where its value is the one under which
        the run did what it does now, and refused, naming it, where it is not; so is a removed
        value of a field (`REMOVED_CHOICES`)."""
        if not isinstance(data, dict):
            raise ValueError(f"config: expected a dict, got {type(data).__name__}")
        kept = {k: v for k, v in data.items() if k not in REMOVED_FIELDS}
        for name in REMOVED_FIELDS.keys() & data.keys():
            harmless, what = REMOVED_FIELDS[name]
            value = data[name]
            if isinstance(harmless, type):
                ok = isinstance(value, harmless)
            else:
                ok = harmless is None or value == harmless
            if not ok:
                raise ValueError(
                    f"{name}: was removed ({what}); this run was saved with {value!r}, which "
                    f"the package no longer supports"
                )
        return cls.from_dict({**SAVED_BEFORE, **kept})

    def to_json(self, path: str | os.PathLike | None = None) -> str:
        """Serialise to JSON text, also written to `path` when given."""
        text = json.dumps(self.to_dict(), indent=2, sort_keys=True)
        if path is not None:
            with open(path, "w", encoding="utf-8") as fh:
                fh.write(text + "\n")
        return text

    @classmethod
    def from_json(cls, source: str | os.PathLike) -> ScenarioConfig:
        """Load from a JSON file path, or from JSON text (a string starting with '{')."""
        if isinstance(source, str) and source.lstrip().startswith("{"):
            data = json.loads(source)
        else:
            with open(source, encoding="utf-8") as fh:
                data = json.load(fh)
        return cls.from_dict(data)
