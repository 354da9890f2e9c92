"""The package's layering, enforced on its imports (parsed with ``ast``, nothing is imported).

Layers, bottom up (the API index of the docs site lists the modules):

- physics: antenna, channel, sensing, flight, and config (the scenario's settings; it also holds
  `check_rule` and `check_known_fields`, the two checks every config makes, learners' included,
  and `check_device`, the check of every device argument);
- association: assoc;
- environment: readings (how the action is read), scenario (the slot's state and physics, the
  episode's draws), observation, env;
- learners: the shared pieces nets, buffers, agent, and the learners sac, ddpg, ppo, cmaes;
- orchestration: train (with presets, tasks, collect, evaluation), cli, experiments (with
  figures, pool, results, plots, optimum_figure), demo, record, optimise, planner, allocator
  and the package ``__init__``.

Rules: a physics module imports physics modules only; assoc imports physics; an environment
module imports physics, assoc and environment modules; a shared learner piece imports shared
learner pieces and config (nothing else); a learner imports only those (no other learner, no
physics or environment module, no training loop), so each learner reads as one file over the
shared pieces; orchestration may import anything. And there is no import cycle among the
package's modules at all.

Every ``maisac`` import counts, wherever it stands: module level, inside a function (a lazy
import), or under ``if TYPE_CHECKING:``, since each is a dependency of the module that writes it.
There is no exception. An edge is what the statement names (``from maisac.env import X`` is
maisac -> maisac.env), not what importing it runs: every ``maisac.X`` import first runs the
package ``__init__``, which imports env and so every physics module; that is the package's entry
point, not a dependency of the module.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "maisac"

PHYSICS = {"antenna", "channel", "sensing", "flight", "config"}
ASSOCIATION = {"assoc"}
ENVIRONMENT = {"readings", "scenario", "observation", "env"}
SHARED = {"nets", "buffers", "agent"}
LEARNERS = {"sac", "ddpg", "ppo", "cmaes"}
ORCHESTRATION = {
    "train", "checkpoint", "metrics", "cli", "experiments", "demo", "record", "optimise", "planner",
    "profiles", "runfolder", "plan", "ray_backend", "__init__",
    "figures", "pool", "results", "plots", "optimum_figure",
    "presets", "tasks", "collect", "evaluation", "allocator",
}  # fmt: skip

ALLOWED = {
    **{m: PHYSICS for m in PHYSICS},
    **{m: PHYSICS for m in ASSOCIATION},
    **{m: PHYSICS | ASSOCIATION | ENVIRONMENT for m in ENVIRONMENT},
    **{m: SHARED | {"config"} for m in SHARED | LEARNERS},
}
"""Module -> the modules it may import; orchestration modules are not listed (anything)."""


def modules() -> dict[str, Path]:
    return {p.stem: p for p in sorted(PACKAGE.glob("*.py"))}


def imports(path: Path, known: set[str]) -> set[str]:
    """The package modules ``path`` imports anywhere in it ("__init__" for the package itself)."""
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: from . import x / from .x import y
                base = "maisac" + (f".{node.module}" if node.module else "")
            else:
                base = node.module or ""
            # from maisac import x: x may be a module of the package
            names = [f"{base}.{a.name}" for a in node.names] if base == "maisac" else [base]
        else:
            continue
        for name in names:
            parts = name.split(".")
            if parts[0] != "maisac":
                continue
            out.add(parts[1] if len(parts) > 1 and parts[1] in known else "__init__")
    out.discard(path.stem)
    return out


def graph() -> dict[str, set[str]]:
    mods = modules()
    return {name: imports(path, set(mods)) for name, path in mods.items()}


def test_every_module_has_a_layer():
    """A new module must be placed in a layer (here) before it can be used."""
    layered = PHYSICS | ASSOCIATION | ENVIRONMENT | SHARED | LEARNERS | ORCHESTRATION
    assert set(modules()) == layered


def test_the_parser_sees_lazy_and_type_checking_imports(tmp_path):
    src = tmp_path / "x.py"
    src.write_text(
        "from typing import TYPE_CHECKING\n"
        "import maisac\n"
        "from maisac import env\n"
        "if TYPE_CHECKING:\n    from maisac.train import RunConfig\n"
        "def f():\n    import maisac.sac as s\n    from maisac.config import SCHEMES\n",
        encoding="utf-8",
    )
    known = {"env", "train", "sac", "config"}
    assert imports(src, known) == {"__init__", "env", "train", "sac", "config"}


@pytest.mark.parametrize("module", sorted(ALLOWED))
def test_module_imports_only_lower_layers(module):
    bad = graph()[module] - ALLOWED[module]
    allowed = sorted(ALLOWED[module])
    assert not bad, f"maisac.{module} imports {sorted(bad)}; it may import only {allowed}"


def test_there_is_no_import_cycle():
    g = graph()
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        path.append(m)
        for n in sorted(g.get(m, ())):
            if state.get(n) == 1:
                cycle = path[path.index(n) :] + [n]
                pytest.fail("import cycle: " + " -> ".join(f"maisac.{c}" for c in cycle))
            if n not in state:
                visit(n)
        path.pop()
        state[m] = 2

    for m in sorted(g):
        if m not in state:
            visit(m)
