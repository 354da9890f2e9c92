"""MkDocs hook: the site's pages that live outside ``docs/``, and the API reference.

- ``README.md`` is the site's home page and ``benchmarks/README.md`` (with ``probes/README.md``)
  its Benchmarks pages, read from where they are (`SOURCES`), not copied into ``docs/``.
- The API reference has one page per public module of ``maisac/`` (``::: maisac.MODULE``, drawn
  by mkdocstrings from the docstrings), listed from the package's files at build time, so a new
  module gets its page without an edit here; ``api/index.md`` lists them with their docstrings'
  first lines.
- Links between the repository's files are written as relative paths, so that they work on the
  repository's web view; here they are rewritten to the site's pages (`site_link`). A link to a
  repository file that is no page of the site (a script, a CSV) becomes its path in code; a link
  to a file that does not exist is left alone, and ``mkdocs build --strict`` fails on it.
"""

from __future__ import annotations

import ast
import posixpath
import re
from pathlib import Path

from mkdocs.structure.files import File

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = "maisac"
SOURCES = {
    "README.md": "index.md",
    "benchmarks/README.md": "benchmarks.md",
    "benchmarks/probes/README.md": "probes.md",
}
"""Repository path of a page outside docs/ -> its path on the site."""
LINK = re.compile(r"(!?)\[([^\]]*)\]\(([^)\s]+)\)")


def public_modules(root: Path = ROOT) -> list[str]:
    """Dotted names of the package's public modules (no part starts with ``_``), sorted."""
    names = []
    for path in sorted((root / PACKAGE).rglob("*.py")):
        parts = list(path.relative_to(root).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        if all(not p.startswith("_") for p in parts):
            names.append(".".join(parts))
    return sorted(names, key=lambda n: (n != PACKAGE, n))


def first_paragraph(module: str, root: Path = ROOT) -> str:
    """First paragraph of a module's docstring, on one line, read without importing it."""
    path = root / Path(*module.split("."))
    path = path / "__init__.py" if path.is_dir() else path.with_suffix(".py")
    doc = ast.get_docstring(ast.parse(path.read_text(encoding="utf-8"))) or ""
    return " ".join(doc.strip().split("\n\n")[0].split())


def api_uri(module: str) -> str:
    return "api/index.md" if module == PACKAGE else f"api/{module.removeprefix(PACKAGE + '.')}.md"


def api_index(modules: list[str]) -> str:
    """The API reference's first page: the package docstring and a table of the modules."""

    def row(m: str) -> str:
        link = posixpath.relpath(api_uri(m), "api")
        return f"| [`{m}`]({link}) | {first_paragraph(m).replace('|', '/')} |"

    rows = "\n".join(row(m) for m in modules if m != PACKAGE)
    return (
        f"# API reference\n\nOne page per module, drawn from its docstrings. The package:\n\n"
        f"::: {PACKAGE}\n    options:\n      members: false\n\n"
        f"## Modules\n\n| module | what |\n|---|---|\n{rows}\n"
    )


def on_config(config):
    modules = public_modules()
    pages = [{"Overview": "api/index.md"}] + [{m: api_uri(m)} for m in modules if m != PACKAGE]
    config.nav = [*config.nav, {"API reference": pages}]
    return config


def on_files(files, config):
    for src, uri in SOURCES.items():
        files.append(File.generated(config, uri, abs_src_path=str(ROOT / src)))
    modules = public_modules()
    files.append(File.generated(config, "api/index.md", content=api_index(modules)))
    for m in modules:
        if m != PACKAGE:
            files.append(File.generated(config, api_uri(m), content=f"# `{m}`\n\n::: {m}\n"))
    return files


def repo_path(page) -> str | None:
    """Where a page's Markdown lives in the repository (None for a generated API page)."""
    for src, uri in SOURCES.items():
        if page.file.src_uri == uri:
            return src
    if page.file.abs_src_path is None:
        return None
    return Path(page.file.abs_src_path).resolve().relative_to(ROOT).as_posix()


def site_uri(path: str) -> str | None:
    """The site's path of a repository file, None if it is no part of the site."""
    if path in SOURCES:
        return SOURCES[path]
    if path.startswith("docs/") and not path.endswith(".py"):
        return path.removeprefix("docs/")
    return None


def site_link(match: re.Match, page_repo: str, page_uri: str) -> str:
    bang, text, target = match.groups()
    if re.match(r"^([a-z]+:|#|/)", target):
        return match.group(0)
    path, _, anchor = target.partition("#")
    resolved = posixpath.normpath(posixpath.join(posixpath.dirname(page_repo), path))
    uri = site_uri(resolved)
    if uri is None:
        if (ROOT / resolved).exists() and not bang:
            return f"{text} (`{resolved}`)" if text.strip("`") != resolved else f"`{resolved}`"
        return match.group(0)
    rel = posixpath.relpath(uri, posixpath.dirname(page_uri) or ".")
    return f"{bang}[{text}]({rel}{'#' + anchor if anchor else ''})"


def on_page_markdown(markdown, page, config, files):
    page_repo = repo_path(page)
    if page_repo is None:
        return markdown
    return LINK.sub(lambda m: site_link(m, page_repo, page.file.src_uri), markdown)
