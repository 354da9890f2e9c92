"""The documentation says what the code does: the README's two commands, its length, every
``maisac`` command line the docs show, the links between the repository's files, and the names
the README's code imports. (The site itself is built by ``mkdocs build --strict`` in .ci/run.)"""

from __future__ import annotations

import ast
import re
import shlex
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = [README, ROOT / "benchmarks" / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
PLACEHOLDERS = {"S": "0", "N": "2"}  # `--seed S`, `--jobs N` in the docs' command lines
FENCE = re.compile(r"^```(\w*)\n(.*?)^```", re.M | re.S)
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")


def blocks(path: Path, lang: str) -> list[str]:
    return [body for kind, body in FENCE.findall(path.read_text(encoding="utf-8")) if kind == lang]


def shell_lines(body: str) -> list[str]:
    """A bash block's command lines, continuations joined, comments dropped."""
    lines = (line.split(" #")[0].strip() for line in body.replace("\\\n", " ").splitlines())
    return [line for line in lines if line and not line.startswith("#")]


def command_lines(path: Path) -> list[str]:
    return [line for body in blocks(path, "bash") for line in shell_lines(body)]


def ci_commands() -> list[str]:
    lines = (ROOT / ".ci" / "run").read_text(encoding="utf-8").splitlines()
    skip = ("#", "set ", "cd ", "export ")
    return [s for s in (line.strip() for line in lines) if s and not s.startswith(skip)]


def test_readme_is_a_short_guide():
    assert len(README.read_text(encoding="utf-8").splitlines()) <= 300


def test_readme_test_command_is_what_ci_runs():
    commands = shell_lines(blocks(README, "bash")[0])
    ci = " && ".join(ci_commands())
    assert ci in commands, f"README's test command must be .ci/run's: {ci}"
    assert "maisac demo" in commands[0]  # command 1: the main job


@pytest.mark.parametrize("page", DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_maisac_command_line_parses(page):
    """Each ``maisac ...`` line of a page's bash blocks is accepted by the real parser (so a
    renamed or removed option in the docs fails here)."""
    from maisac.cli import build_parser

    for line in command_lines(page):
        for part in line.split("&&"):
            argv = shlex.split(part)
            if not argv or argv[0] != "maisac":
                continue
            argv = [PLACEHOLDERS.get(a, a) for a in argv[1:]]
            try:
                build_parser().parse_args(argv)
            except SystemExit as exc:
                pytest.fail(f"{page.name}: `{part.strip()}` is refused by the parser ({exc})")


@pytest.mark.parametrize("page", DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_links_point_to_files_that_exist(page):
    text = FENCE.sub("", page.read_text(encoding="utf-8"))
    for target in LINK.findall(text):
        if re.match(r"^([a-z]+:|#)", target):
            continue
        path = (page.parent / target.partition("#")[0]).resolve()
        assert path.exists(), f"{page.name} links to {target}, which does not exist"


def test_readme_code_imports_what_exists():
    import importlib

    for body in blocks(README, "python"):
        for node in ast.walk(ast.parse(body)):
            if isinstance(node, ast.ImportFrom) and node.module.startswith("maisac"):
                module = importlib.import_module(node.module)
                for alias in node.names:
                    assert hasattr(module, alias.name), f"{node.module}.{alias.name}"
            if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name):
                if node.value.id == "maisac":
                    assert hasattr(importlib.import_module("maisac"), node.attr), node.attr


def test_readme_environment_snippet_runs():
    """The README's first Python block: make the environment, reset, step, the vector env."""
    code = blocks(README, "python")[0].replace("num_envs=256", "num_envs=2")
    exec(compile(code, "README.md", "exec"), {})


def resolve(dotted: str) -> bool:
    """Whether ``maisac.a.b`` names a module or an attribute of one."""
    import importlib

    parts = dotted.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        for name in parts[i:]:
            if not hasattr(obj, name):
                return False
            obj = getattr(obj, name)
        return True
    return False


@pytest.mark.parametrize("page", DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_dotted_maisac_name_exists(page):
    """Each `maisac.module.name` a page quotes in code is a real module or attribute (a name that
    moved or was removed fails here, as a broken link fails the site build)."""
    text = page.read_text(encoding="utf-8")
    names = set(re.findall(r"`(maisac(?:\.[A-Za-z_]\w*)+)", text))
    missing = sorted(n for n in names if not resolve(n))
    assert not missing, f"{page.name} names what does not exist: {missing}"
