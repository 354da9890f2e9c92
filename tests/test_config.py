"""ScenarioConfig: model.md §1 defaults, derived values, refusals, round trips.

Expected numbers are written out from model.md §1 (and paper Table I), not read back from the code.
"""

import dataclasses
import json
import math
import re

import pytest
from hypothesis import given
from hypothesis import strategies as st

from maisac.config import (
    ScenarioConfig,
    db_to_lin,
    dbm_to_watt,
    lin_to_db,
    watt_to_dbm,
)

# ------------------------------------------------------------------------ defaults (model.md §1)

SPEC_DEFAULTS = {
    "area_m": 500.0,
    "n_uav": 3,
    "z_min_m": 80.0,
    "z_max_m": 120.0,
    "v_max_m": 4.0,
    "d0_m": 20.0,
    "p_max_dbm": 30.0,
    "k_users": 9,
    "k_targets": 3,
    "user_speed_max": 0.8,
    "user_resample_slots": 10,
    "user_layout": "hotspots",
    "n_hotspots": 3,
    "hotspot_sigma_m": 40.0,
    "n_antennas": 4,
    "d_off_m": 0.625,
    "d_min_m": 0.0625,
    "carrier_hz": 2.4e9,
    "bandwidth_hz": 20e6,
    "noise_dbm": -110.0,
    "noise_psd_dbm_hz": None,
    "target_rcs_m2": 10.0,
    "clutter_rcs_mean_m2": 1.0,
    "gamma_thr_db": 10.0,
    "attitude_std_deg": 3.0,
    "iota_rad": 0.0,
    "episode_slots": 200,
    "recluster_slots": 10,
    "hdbscan_min_cluster_size": 2,
    "hdbscan_min_samples": 2,
    "f1": 1.0,
    "f_col": 5.0,
    "sensing_ratio_cap": 10.0,
    "scheme": "proposed",
    "circle_radius_m": 150.0,
    "circle_height_m": 100.0,
}


@pytest.mark.parametrize("name, expected", sorted(SPEC_DEFAULTS.items()))
def test_default_field_matches_spec(name, expected):
    value = getattr(ScenarioConfig(), name)
    assert value == expected
    assert type(value) is type(expected)


def test_derived_defaults_match_spec():
    cfg = ScenarioConfig()
    assert cfg.wavelength_m == pytest.approx(0.125, rel=1e-12)
    # beta_0 = (lambda / 4 pi)^2 = -40.05 dB (model.md §1).
    assert cfg.beta0 == pytest.approx((0.125 / (4 * math.pi)) ** 2, rel=1e-12)
    assert 10 * math.log10(cfg.beta0) == pytest.approx(-40.05, abs=0.005)
    # kappa^2 = lambda^2 / (4 pi)^3, the bistatic radar equation's constant.
    assert cfg.kappa2 == pytest.approx(0.125**2 / (4 * math.pi) ** 3, rel=1e-12)
    assert cfg.p_max_w == pytest.approx(1.0, rel=1e-12)  # 30 dBm
    assert cfg.noise_w == pytest.approx(1e-14, rel=1e-12)  # -110 dBm total
    assert cfg.xi == 6  # ceil(12 / 3) + 2
    assert isinstance(cfg.xi, int)
    assert cfg.hdbscan_epsilon_m == pytest.approx(50.0)
    assert cfg.gamma_thr == pytest.approx(10.0)
    assert cfg.repulsion_range_m == pytest.approx(80.0)  # 4 D_0


def test_xi_rounds_up():
    # ceil((10 + 3) / 3) + 2 = 5 + 2 = 7
    assert ScenarioConfig(k_users=10).xi == 7
    assert ScenarioConfig(max_load=9).xi == 9


def test_noise_psd_alternative_is_psd_times_bandwidth():
    # Table I read literally: -110 dBm/Hz over 20 MHz = -110 + 73.01 = -36.99 dBm = 2e-7 W.
    cfg = ScenarioConfig(noise_psd_dbm_hz=-110.0)
    assert cfg.noise_w == pytest.approx(1e-14 * 20e6, rel=1e-12)
    assert watt_to_dbm(cfg.noise_w) == pytest.approx(-37.0, abs=0.02)


def test_beta0_and_kappa2_overrides():
    cfg = ScenarioConfig(beta0_db=-30.0, kappa2_db=-50.0)
    assert cfg.beta0 == pytest.approx(1e-3)
    assert cfg.kappa2 == pytest.approx(1e-5)


def test_wavelength_follows_carrier():
    assert ScenarioConfig(carrier_hz=3e9).wavelength_m == pytest.approx(0.1)


def test_unit_conversions():
    assert db_to_lin(10.0) == pytest.approx(10.0)
    assert db_to_lin(-30.0) == pytest.approx(1e-3)
    assert lin_to_db(100.0) == pytest.approx(20.0)
    assert lin_to_db(0.0) == -math.inf
    assert dbm_to_watt(30.0) == pytest.approx(1.0)
    assert dbm_to_watt(-110.0) == pytest.approx(1e-14)
    assert watt_to_dbm(1e-3) == pytest.approx(0.0, abs=1e-12)
    assert watt_to_dbm(dbm_to_watt(-37.5)) == pytest.approx(-37.5)


# ---------------------------------------------------------------------------- valid edge cases


@pytest.mark.parametrize(
    "changes",
    [
        {"k_users": 0},
        {"k_targets": 0},
        {"k_users": 0, "k_targets": 0},
        {"n_uav": 2},
        {"n_antennas": 1},
        # (M - 1) D_min = 2 D_off exactly: the antennas fill the rail, still feasible.
        {"n_antennas": 21},
        {"z_min_m": 100.0, "z_max_m": 100.0},
        {"max_load": 4},  # 4 * 3 = 12 = K_c + K_s exactly
    ],
)
def test_valid_edge_configs_are_accepted(changes):
    cfg = ScenarioConfig(**changes)
    for name, value in changes.items():
        assert getattr(cfg, name) == value


def test_integral_float_for_int_field_becomes_int():
    cfg = ScenarioConfig(n_uav=4.0, k_users=12.0)
    assert cfg.n_uav == 4 and type(cfg.n_uav) is int
    assert cfg.k_users == 12 and type(cfg.k_users) is int


def test_int_for_float_field_becomes_float():
    cfg = ScenarioConfig(area_m=400, p_max_dbm=20)
    assert cfg.area_m == 400.0 and type(cfg.area_m) is float
    assert type(cfg.p_max_dbm) is float


def test_config_is_frozen():
    cfg = ScenarioConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.n_uav = 5


# ------------------------------------------------------------------------ refusals (model.md §1)

NAN, INF = float("nan"), float("inf")

REFUSALS = [
    # the rules model.md §1 lists
    ({"n_antennas": 22}, "d_min_m"),  # 21 * 0.0625 = 1.3125 > 2 * 0.625
    ({"d_off_m": 0.09}, "d_min_m"),  # 3 * 0.0625 = 0.1875 > 0.18
    ({"z_min_m": 100.0, "z_max_m": 90.0}, "z_max_m"),
    ({"n_uav": 1}, "n_uav"),
    ({"n_uav": 0}, "n_uav"),
    ({"n_antennas": 0}, "n_antennas"),
    ({"k_users": -1}, "k_users"),
    ({"k_targets": -2}, "k_targets"),
    ({"max_load": 3}, "max_load"),  # 3 * 3 = 9 < 12
    ({"max_load": 0}, "max_load"),
    # NaN and infinities
    ({"area_m": NAN}, "area_m"),
    ({"p_max_dbm": NAN}, "p_max_dbm"),
    ({"noise_dbm": INF}, "noise_dbm"),
    ({"carrier_hz": -INF}, "carrier_hz"),
    ({"noise_psd_dbm_hz": NAN}, "noise_psd_dbm_hz"),
    ({"beta0_db": INF}, "beta0_db"),
    ({"n_uav": NAN}, "n_uav"),
    ({"k_users": INF}, "k_users"),
    # wrong types
    ({"area_m": "500"}, "area_m"),
    ({"area_m": None}, "area_m"),
    ({"n_uav": "3"}, "n_uav"),
    ({"p_max_dbm": True}, "p_max_dbm"),
    ({"n_antennas": True}, "n_antennas"),
    ({"n_antennas": 9.5}, "n_antennas"),
    ({"k_users": 9.5}, "k_users"),
    ({"max_load": 2.5}, "max_load"),
    ({"noise_psd_dbm_hz": "x"}, "noise_psd_dbm_hz"),
    ({"scheme": 3}, "scheme"),
    ({"user_layout": None}, "user_layout"),
    ({"beam_action": None}, "beam_action"),
    # nonsensical values
    ({"scheme": "scheme9"}, "scheme"),
    ({"user_layout": "grid"}, "user_layout"),
    ({"beam_action": "mr_residual"}, "beam_action"),  # removed (issue 29)
    ({"area_m": 0.0}, "area_m"),
    ({"bandwidth_hz": 0.0}, "bandwidth_hz"),
    ({"carrier_hz": -2.4e9}, "carrier_hz"),
    ({"d_min_m": 0.0}, "d_min_m"),
    ({"d_off_m": -0.1}, "d_off_m"),
    ({"z_min_m": 0.0}, "z_min_m"),
    ({"v_max_m": 0.0}, "v_max_m"),
    ({"target_rcs_m2": 0.0}, "target_rcs_m2"),
    ({"circle_height_m": 130.0}, "circle_height_m"),
    ({"circle_radius_m": 300.0}, "circle_radius_m"),
]


@pytest.mark.parametrize("changes, field_name", REFUSALS, ids=lambda x: str(x))
def test_invalid_config_raises_value_error_naming_the_field(changes, field_name):
    with pytest.raises(ValueError, match=field_name):
        ScenarioConfig(**changes)


def test_refusal_states_the_rule():
    with pytest.raises(ValueError, match=r"d_min_m.*2 \* d_off_m"):
        ScenarioConfig(n_antennas=22)
    with pytest.raises(ValueError, match=r"max_load.*k_users \+ k_targets"):
        ScenarioConfig(max_load=3)
    with pytest.raises(ValueError, match=r"n_uav.*>= 2"):
        ScenarioConfig(n_uav=1)
    with pytest.raises(ValueError, match=r"z_max_m.*z_min_m"):
        ScenarioConfig(z_min_m=100.0, z_max_m=90.0)


# ---------------------------------------------------------------------------- round trips

NON_DEFAULT = {
    "n_uav": 4,
    "k_users": 12,
    "k_targets": 0,
    "n_antennas": 8,
    "p_max_dbm": 27.5,
    "noise_psd_dbm_hz": -174.0,
    "beta0_db": -41.25,
    "max_load": 5,
    "scheme": "scheme3",
    "user_layout": "uniform",
    "gamma_thr_db": 0.1,
}


@pytest.mark.parametrize("cfg", [ScenarioConfig(), ScenarioConfig(**NON_DEFAULT)])
def test_dict_round_trip(cfg):
    data = cfg.to_dict()
    json.dumps(data)  # plain, JSON-serialisable
    back = ScenarioConfig.from_dict(data)
    assert back == cfg
    assert back.to_dict() == data


@pytest.mark.parametrize("cfg", [ScenarioConfig(), ScenarioConfig(**NON_DEFAULT)])
def test_json_text_round_trip(cfg):
    text = cfg.to_json()
    back = ScenarioConfig.from_json(text)
    assert back == cfg


def test_json_file_round_trip(tmp_path):
    cfg = ScenarioConfig(**NON_DEFAULT)
    path = tmp_path / "cfg.json"
    text = cfg.to_json(path)
    assert json.loads(path.read_text()) == json.loads(text) == cfg.to_dict()
    assert ScenarioConfig.from_json(path) == cfg  # a Path
    assert ScenarioConfig.from_json(str(path)) == cfg  # a str path


def test_partial_dict_uses_defaults():
    cfg = ScenarioConfig.from_dict({"k_users": 15})
    assert cfg == ScenarioConfig(k_users=15)


def test_json_integral_floats_are_ints():
    cfg = ScenarioConfig.from_json('{"n_uav": 4.0, "k_users": 6.0}')
    assert type(cfg.n_uav) is int and cfg.n_uav == 4


@given(
    p_max_dbm=st.floats(-10, 40),
    noise_dbm=st.floats(-130, -60),
    k_users=st.integers(0, 30),
    n_antennas=st.integers(1, 8),
    iota=st.floats(-math.pi, math.pi),
)
def test_json_round_trip_property(p_max_dbm, noise_dbm, k_users, n_antennas, iota):
    cfg = ScenarioConfig(
        p_max_dbm=p_max_dbm,
        noise_dbm=noise_dbm,
        k_users=k_users,
        n_antennas=n_antennas,
        iota_rad=iota,
    )
    assert ScenarioConfig.from_json(cfg.to_json()) == cfg


def test_unknown_keys_are_refused():
    with pytest.raises(ValueError, match="n_uavs"):
        ScenarioConfig.from_dict({"n_uavs": 3})
    with pytest.raises(ValueError, match="bogus"):
        ScenarioConfig.from_json('{"k_users": 9, "bogus": 1}')
    with pytest.raises(ValueError, match="n_uavs"):
        ScenarioConfig().replace(n_uavs=3)


def test_from_dict_refuses_a_non_dict():
    with pytest.raises(ValueError):
        ScenarioConfig.from_dict([("n_uav", 3)])


def test_from_dict_validates():
    with pytest.raises(ValueError, match="n_uav"):
        ScenarioConfig.from_dict({"n_uav": 1})


def test_replace_changes_one_field_and_validates():
    cfg = ScenarioConfig()
    new = cfg.replace(k_users=12, n_antennas=6)
    assert new.k_users == 12 and new.n_antennas == 6
    assert cfg.k_users == 9 and cfg.n_antennas == 4  # original untouched
    assert new == ScenarioConfig(k_users=12, n_antennas=6)
    assert new.xi == 7  # derived values follow: ceil(15 / 3) + 2
    with pytest.raises(ValueError, match="n_uav"):
        cfg.replace(n_uav=1)
    with pytest.raises(ValueError, match="n_antennas"):
        cfg.replace(n_antennas=2.5)


def test_numpy_scalars_are_accepted_as_plain_numbers():
    import numpy as np

    cfg = ScenarioConfig(k_users=np.int64(12), p_max_dbm=np.float32(20.0))
    assert cfg.k_users == 12 and type(cfg.k_users) is int
    assert cfg.p_max_dbm == 20.0 and type(cfg.p_max_dbm) is float
    assert ScenarioConfig.from_json(cfg.to_json()) == cfg


def test_beam_action_is_validated():
    assert ScenarioConfig().beam_action == "wmmse"  # the reading that learns (docs/model.md)
    assert ScenarioConfig(beam_action="slnr").beam_action == "slnr"
    assert (
        ScenarioConfig(beam_action="absolute", flight_action="residual").beam_action == "absolute"
    )  # the paper's
    with pytest.raises(ValueError, match="beam_action"):
        ScenarioConfig(beam_action="relative")
    with pytest.raises(ValueError, match="^beam_action: 'mr_residual' was removed"):
        ScenarioConfig(beam_action="mr_residual")  # measured, not adopted (issue 29)


def test_power_action_is_validated():
    assert ScenarioConfig().power_action == "entity"
    assert ScenarioConfig(power_action="slot").power_action == "slot"  # model.md §7
    with pytest.raises(ValueError, match="power_action"):
        ScenarioConfig(power_action="uav")


def test_array_compensation_reading_is_validated():
    assert ScenarioConfig().array_compensation == "level"  # model.md §3, revised 2026-12-15
    assert ScenarioConfig(array_compensation="body_normal").array_compensation == "body_normal"
    with pytest.raises(ValueError, match="array_compensation"):
        ScenarioConfig(array_compensation="gimbal")


# ------------------------------------------------------------------ physical ranges (issue 13)
from maisac.config import _OPEN_LOW, RANGES  # noqa: E402


def _outside(name):
    low, high, _, _ = RANGES[name]
    step = 1 if isinstance(high, int) else max(abs(high), 1.0)
    below = low if name in _OPEN_LOW else low - step
    return [high + step, below]


def test_every_numeric_field_has_a_physical_range():
    numeric = {
        f.name
        for f in dataclasses.fields(ScenarioConfig)
        if not isinstance(getattr(ScenarioConfig(), f.name), str)
    }
    assert set(RANGES) == numeric
    cfg = ScenarioConfig()
    for name, (low, high, _, _) in RANGES.items():
        value = getattr(cfg, name)
        assert value is None or low <= value <= high, name  # the paper's defaults are inside


@pytest.mark.parametrize("name", sorted(RANGES))
def test_a_value_outside_its_physical_range_is_refused_naming_the_field_and_range(name):
    low, high, unit, _ = RANGES[name]
    for bad in _outside(name):
        want = rf"^{name}: must be in .{re.escape(f'{low:g}, {high:g}]')}"
        with pytest.raises(ValueError, match=want) as exc:
            ScenarioConfig(**{name: bad})
        assert unit.strip() in str(exc.value)


@pytest.mark.parametrize(
    ("changes", "field_name"),
    [
        ({"gamma_thr_db": 1e4}, "gamma_thr_db"),  # OverflowError before
        ({"p_max_dbm": 1e4}, "p_max_dbm"),
        ({"carrier_hz": 1e-300}, "carrier_hz"),  # NaN reward and observation before
        ({"noise_dbm": -1e4}, "noise_dbm"),  # infinite SINR before
        ({"d0_m": 1e6}, "d0_m"),
        ({"d0_m": 300.0}, "d0_m"),  # 3 UAVs, 500 m: d0_m <= 500 / ceil(sqrt 3) = 250
        ({"n_uav": 2000}, "n_uav"),  # 400 s a step before
        ({"k_users": 10**6}, "k_users"),
        ({"episode_slots": 10**12}, "episode_slots"),
    ],
)
def test_the_values_of_issue_13_are_refused(changes, field_name):
    with pytest.raises(ValueError, match=f"^{field_name}: must be"):
        ScenarioConfig(**changes)


def test_d0_must_leave_room_for_every_uav():
    with pytest.raises(ValueError, match=r"d0_m: must be <= area_m / ceil\(sqrt\(n_uav\)\) = 250"):
        ScenarioConfig(d0_m=251.0)
    assert ScenarioConfig(d0_m=250.0).d0_m == 250.0
    assert ScenarioConfig(n_uav=100, d0_m=50.0).n_uav == 100  # 10 x 10 grid, 50 m apart


def test_every_value_the_project_uses_is_inside_the_ranges():
    """The README's, examples' and experiments' values: the sweeps and the --set examples."""
    from maisac.experiments import SWEEPS

    for param, values in SWEEPS.values():
        for v in values:
            ScenarioConfig(**{param: v})
    for changes in (
        {"gamma_thr_db": 15},
        {"episode_slots": 50},
        {"k_users": 1000, "k_targets": 3},  # benchmarks/bench_assoc.py
        {"noise_psd_dbm_hz": -174.0},
        {"carrier_hz": 3e9, "beta0_db": -30.0, "kappa2_db": -50.0},
        {"sensing_ratio_cap": 1e6, "f1": 0.5, "f_col": 0.0},
        {"gamma_thr_db": -60.0},
    ):
        ScenarioConfig(**changes)


def test_from_saved_reads_a_scenario_saved_before_a_field_as_it_was_run():
    """A run saves every field; one saved before observation_features existed observed the
    state (18) alone, and reloads so (make_env, resume, checkpoint comparison all use it)."""
    from maisac.config import SAVED_BEFORE
    from maisac.tasks import make_env

    full = ScenarioConfig().to_dict()
    old = {k: v for k, v in full.items() if k != "observation_features"}
    assert ScenarioConfig.from_saved(old).observation_features == "none"
    assert ScenarioConfig.from_dict(old).observation_features == "sinr"  # a user's partial dict
    assert ScenarioConfig.from_saved(full) == ScenarioConfig()
    assert set(SAVED_BEFORE) <= set(full)
    with pytest.raises(ValueError, match="nonsense"):
        ScenarioConfig.from_saved({**old, "nonsense": 1})
    env = make_env({"id": "maisac/MAISAC-v0", "scenario": old})
    assert env.observation_space.shape == (385,)


# ------------------------------------------------------------------ one table of choices (issue 29)
def test_every_string_field_has_its_choices_in_one_table():
    from maisac.config import CHOICES

    # the heuristic's flight: the default "ascent" refuses the free beams of beam_action
    # 'absolute' (test_the_ascent_flight_refuses_free_beams_and_the_flight_model)
    assert ScenarioConfig().flight_action in CHOICES["flight_action"]
    cfg = ScenarioConfig(flight_action="residual")
    strings = {f.name for f in dataclasses.fields(cfg) if isinstance(getattr(cfg, f.name), str)}
    assert set(CHOICES) == strings
    for name, allowed in CHOICES.items():
        assert getattr(cfg, name) in allowed, name
        for value in allowed:
            assert getattr(cfg.replace(**{name: value}), name) == value
        with pytest.raises(ValueError, match=rf"^{name}: must be one of"):
            cfg.replace(**{name: "nonsense"})


def test_config_does_not_import_the_physics():
    """config.py is the ground floor: the reading names (COMPENSATIONS included) live there."""
    import ast
    from pathlib import Path

    import maisac.antenna
    import maisac.config

    tree = ast.parse(Path(maisac.config.__file__).read_text(encoding="utf-8"))
    names = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module} | {
        a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names
    }
    assert not {m for m in names if m.startswith("maisac")}
    assert maisac.antenna.COMPENSATIONS is maisac.config.COMPENSATIONS


# ------------------------------------------------------------------ removed fields (issue 29)
@pytest.mark.parametrize(
    "removed",
    [{"f2": 1.0}, {"f2": 7.5}, {"power_logit_scale": 1.0}, {"extra": {"label": "fig7"}}, {}],
)
def test_from_saved_drops_a_removed_field_at_a_value_that_changed_nothing(removed):
    """f2 never fired (the flight map clips to V), so any value loads; power_logit_scale only
    at 1 (the logits were the entries); extra was notes."""
    saved = {**ScenarioConfig().to_dict(), **removed}
    assert ScenarioConfig.from_saved(saved) == ScenarioConfig()


@pytest.mark.parametrize(
    ("removed", "name"),
    [
        ({"power_logit_scale": 3.0}, "power_logit_scale"),
        ({"extra": ["not", "a", "dict"]}, "extra"),
        ({"beam_action": "mr_residual"}, "beam_action"),
    ],
)
def test_from_saved_refuses_a_removed_value_that_changed_behaviour(removed, name):
    saved = {**ScenarioConfig().to_dict(), **removed}
    with pytest.raises(ValueError, match=rf"^{name}: .*removed"):
        ScenarioConfig.from_saved(saved)


@pytest.mark.parametrize("name", ["f2", "power_logit_scale", "extra"])
def test_user_input_with_a_removed_field_is_refused_as_unknown(name):
    value = {"f2": 1.0, "power_logit_scale": 1.0, "extra": {}}[name]
    with pytest.raises(ValueError, match=f"unknown config field.*{name}"):
        ScenarioConfig.from_dict({name: value})
    with pytest.raises(TypeError):
        ScenarioConfig(**{name: value})


def test_with_beams_gives_free_beams_the_heuristics_flight_and_keeps_others():
    """`ScenarioConfig.with_beams`: free beams ('absolute') cannot fly the default 'ascent', so
    it becomes 'residual'; any other flight, and computed beams, keep the flight."""
    assert ScenarioConfig().with_beams("absolute").flight_action == "residual"
    assert ScenarioConfig().with_beams("slnr").flight_action == "ascent"
    kept = ScenarioConfig(flight_action="absolute").with_beams("absolute")
    assert (kept.beam_action, kept.flight_action) == ("absolute", "absolute")
    with pytest.raises(ValueError, match="beam_action"):
        ScenarioConfig().with_beams("nonsense")
