"""The paper's figures as runs (Section IV, model.md §9): which runs each figure needs, how a run
is named, where its folder is, and which run serves a fixed-array scheme.

Nothing here trains or writes: `maisac.experiments` runs these specs, `maisac.results` gathers
their files and `maisac.plots` draws them.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

from maisac.config import SCHEMES, ScenarioConfig
from maisac.profiles import Profile

__all__ = [
    "EVAL_SEED",
    "FIGURES",
    "SWEEPS",
    "FIG5_ALGOS",
    "OPTIMUM_FIGURE",
    "OPTIMUM_TITLE",
    "MA_TWIN",
    "RunSpec",
    "serving_run",
    "figure_runs",
    "default_value",
    "run_hyperparameters",
    "check_overrides",
    "variant_name",
    "variant_profile",
    "run_root",
]

EVAL_SEED = 10_000
"""Reset seed of the first evaluation episode (episode i: EVAL_SEED + i)."""


@dataclass(frozen=True)
class RunSpec:
    """One training-and-evaluation run: learner, scheme, one swept scenario field, seed, and
    whether the figure holds a movable-antenna scheme's arrays fixed."""

    algo: str
    """"sac", "ddpg", "ppo", "cmaes" (trained) or "heuristic" (evaluated only)."""
    scheme: str
    param: str | None = None
    """Swept ScenarioConfig field (n_antennas, k_users, gamma_thr_db) or None."""
    value: Any = None
    seed: int = 0
    fixed_arrays: bool = False
    """The fixed-array twin of a movable-antenna scheme's run: the same run with
    ``antenna_action='fixed'`` (the arrays held at λ/2), e.g. fig3's "proposed, arrays fixed".
    Only for a scheme whose antennas move (`ScenarioConfig.uses_ma`); scheme 2 and scheme 4
    are fixed-array schemes already."""

    def __post_init__(self) -> None:
        if self.fixed_arrays and not ScenarioConfig(scheme=self.scheme).uses_ma:
            raise ValueError(
                f"fixed_arrays: scheme {self.scheme!r} has fixed arrays already; the flag is for "
                "a movable-antenna scheme (proposed, scheme1, scheme3)"
            )

    @property
    def name(self) -> str:
        sweep = f"-{self.param}={self.value}" if self.param is not None else ""
        fa = "-fa" if self.fixed_arrays else ""
        return f"{self.algo}-{self.scheme}{fa}{sweep}-seed{self.seed}"

    def scenario(self, profile: Profile) -> ScenarioConfig:
        cfg = ScenarioConfig(scheme=self.scheme).replace(**dict(profile.scenario))
        if self.fixed_arrays:
            cfg = cfg.replace(antenna_action="fixed")
        return cfg.replace(**{self.param: self.value}) if self.param is not None else cfg


MA_TWIN = {"scheme2": "scheme1", "scheme4": "scheme3"}
"""Each fixed-array (FA) scheme and the movable-antenna scheme it differs from only in that."""


def serving_run(spec: RunSpec, profile: Profile) -> RunSpec:
    """The run whose results serve ``spec``: itself, or, for a fixed-array scheme (2, 4) when
    the arrays are fixed anyway (``antenna_action='fixed'`` after ``profile``'s overrides, the
    default), the same run of its movable-antenna twin (1, 3; `MA_TWIN`). The twins share
    association and flight and differ only in whether the antennas may move
    (`ScenarioConfig.uses_ma`); with fixed arrays neither moves them, so they are one system,
    trained and evaluated alike to the bit (tested). Likewise a run with `RunSpec.fixed_arrays`
    is served by the plain run of its scheme when the arrays are fixed anyway.
    `maisac.experiments.reproduce` trains it once and gives both rows its numbers (their
    ``run_dir`` in the CSV names the twin's folder)."""
    fixed = spec.scenario(profile).antenna_action == "fixed"
    if spec.scheme in MA_TWIN and fixed:
        return replace(spec, scheme=MA_TWIN[spec.scheme])
    if spec.fixed_arrays and replace(spec, fixed_arrays=False).scenario(profile) == spec.scenario(
        profile
    ):
        return replace(spec, fixed_arrays=False)
    return spec


SWEEPS = {
    "fig3": ("n_antennas", (2, 4, 6, 8)),
    "fig6": ("k_users", (6, 9, 12, 15)),
    "fig7": ("gamma_thr_db", (0.0, 5.0, 10.0, 15.0, 20.0)),
}
FIGURES = {
    "fig2": "Sum rate under different schemes: SAC training curves, proposed and schemes 1-4",
    "fig3": "Average rate vs number of antennas M (MA scheme1 vs FA scheme2, proposed with "
    "movable and with fixed arrays)",
    "fig4": "UAV trajectories with users and targets, one evaluated episode (proposed, SAC)",
    "fig5": "Cumulative reward under algorithms: SAC, DDPG, PPO, CMA-ES (proposed)",
    "fig6": "Sum rate vs number of users K_c (K_s = 3)",
    "fig7": "Sum rate vs sensing threshold Gamma_thr",
}
FIG5_ALGOS = ("sac", "ddpg", "ppo", "cmaes")
OPTIMUM_FIGURE = "fig3-optimum"
OPTIMUM_TITLE = "MA gain at the per-slot optimum vs number of antennas M (scheme1 vs scheme2)"
"""The figure that trains nothing: fig3 at the per-slot optimum (`maisac.optimum_figure`)."""


def default_value(param: str) -> Any:
    """The default scenario's value of the field ``param``."""
    return getattr(ScenarioConfig(), param)


def _sweep_runs(fig: str, seed: int) -> list[RunSpec]:
    """The runs of a swept figure (fig3, fig6, fig7) at one seed; its default value is the
    plain run that the other figures share. fig3 asks what movable antennas earn, so it has
    the proposed scheme's fixed-array twin beside scheme1 (MA) and scheme2 (FA)."""
    param, values = SWEEPS[fig]
    schemes = ("proposed", "scheme1", "scheme2") if fig == "fig3" else ("proposed",)
    runs = []
    for v in values:
        p, val = (None, None) if v == default_value(param) else (param, v)
        runs += [RunSpec("sac", s, p, val, seed) for s in schemes]
        if fig == "fig3":
            runs.append(RunSpec("sac", "proposed", p, val, seed, fixed_arrays=True))
        runs.append(RunSpec("heuristic", "proposed", p, val, seed))
    return runs


def figure_runs(fig: str, seeds: Iterable[int]) -> list[RunSpec]:
    """The runs figure ``fig`` needs (model.md §9), shared names across figures."""
    if fig not in FIGURES:
        raise ValueError(f"figure: must be one of {sorted(FIGURES)}, got {fig!r}")
    runs: list[RunSpec] = []
    for seed in seeds:
        if fig == "fig2":
            runs += [RunSpec("sac", s, seed=seed) for s in SCHEMES]
        elif fig == "fig4":
            runs.append(RunSpec("sac", "proposed", seed=seed))
        elif fig == "fig5":
            runs += [RunSpec(a, "proposed", seed=seed) for a in FIG5_ALGOS]
        else:
            runs += _sweep_runs(fig, seed)
    return runs


def run_hyperparameters(algo: str, profile: Profile):
    """The learner config of a figure's run of ``algo`` at ``profile``: the learner's defaults <
    the maisac preset (`FIGURE_PRESET`) < the profile's budget (`maisac.presets.learner_config`)."""
    from maisac.presets import ALGORITHMS, learner_config

    if algo not in ALGORITHMS:
        raise ValueError(f"algorithm: {algo!r} is not available (have {sorted(ALGORITHMS)})")
    # the epochs before the profile's overrides, so that a profile's epochs hold
    budget = {"epochs": profile.epochs, **dict(profile.hyperparameters)}
    return learner_config(algo, FIGURE_PRESET, budget)


FIGURE_PRESET = "maisac"
"""The preset of every figure's learner runs (`maisac.presets.PRESETS`)."""


def check_overrides(
    fig: str, scenario: dict[str, Any], hyperparameters: dict[str, Any], algos: Iterable[str]
) -> None:
    """Refuse overrides a figure cannot take, naming them: scenario overrides apply to every run
    but cannot name ``scheme`` or the figure's swept field; each hyperparameter must be a field of
    at least one of the figure's learners (else it would be silently ignored)."""
    from maisac.presets import ALGORITHMS

    bad = set(scenario) & ({"scheme"} | ({SWEEPS[fig][0]} if fig in SWEEPS else set()))
    if bad:
        raise ValueError(
            f"scenario override {sorted(bad)}: {fig} chooses this field itself; drop the override"
        )
    ScenarioConfig().replace(**scenario)  # unknown fields and invalid values fail here
    known = set().union(*({f.name for f in fields(ALGORITHMS[a][0])} for a in algos))
    unknown = set(hyperparameters) - known
    if unknown:
        raise ValueError(
            f"hyperparameter override {sorted(unknown)}: not a field of any learner of {fig} "
            f"({', '.join(sorted(algos))})"
        )


def variant_name(scenario: dict[str, Any], hyperparameters: dict[str, Any]) -> str:
    """Name of the folder that runs with these overrides live in ("" for none): readable when
    short and safe for a file system (``beam_action=absolute``), else a hash."""
    import hashlib

    items = sorted({**scenario, **hyperparameters}.items())
    if not items:
        return ""
    text = ",".join(f"{k}={v if isinstance(v, str) else json.dumps(v)}" for k, v in items)
    if len(text) <= 80 and all(c.isalnum() or c in "_.=,+-" for c in text):
        return text
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def variant_profile(
    base: Profile, scenario: dict[str, Any], hyperparameters: dict[str, Any]
) -> Profile:
    """``base`` with a variant's scenario and hyperparameter overrides after its own."""
    return Profile(
        base.epochs,
        base.eval_episodes,
        scenario=base.scenario + tuple(scenario.items()),
        hyperparameters=base.hyperparameters + tuple(hyperparameters.items()),
    )


def run_root(root: Path, profile: str, variant: str) -> Path:
    """The folder of a profile's (and variant's) run folders under the output folder ``root``."""
    return root / "runs" / (f"{profile}+{variant}" if variant else profile)
