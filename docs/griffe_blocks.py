"""Griffe extension for the API reference: maisac's docstring blocks as Markdown lists.

maisac's docstrings list their arguments in indented blocks under a bare heading (STYLE.md,
after Sionna):

    Inputs
        uav_pos : [..., N, 3], metres
        point_pos : [..., K, 3], metres
    Returns
        d : [..., N, K], metres

Markdown would run such a block into one paragraph. This extension rewrites each block, in the
docstring text that mkdocstrings renders, as a bold heading and one list item per entry (deeper
lines join the entry above); the source files are not touched. numpy-style blocks (a heading
underlined with dashes) are left to the text as they are.
"""

from __future__ import annotations

import re

from griffe import Extension

HEADINGS = ("Inputs", "Returns", "Raises", "Yields")
ENTRY = re.compile(r"^(\S[^:]*?) : (.*)$")


def _item(text: str) -> str:
    m = ENTRY.match(text)
    return f"- `{m.group(1)}` : {m.group(2)}" if m else f"- {text}"


def markdown_blocks(doc: str) -> str:
    """The docstring with every bare-heading block rewritten as a list."""
    lines = doc.splitlines()
    out: list[str] = []
    i = 0
    while i < len(lines):
        line = lines[i]
        heading = line.strip()
        nxt = lines[i + 1] if i + 1 < len(lines) else ""
        indent = len(line) - len(line.lstrip())
        nxt_indent = len(nxt) - len(nxt.lstrip())
        if heading in HEADINGS and nxt.strip() and nxt_indent > indent:
            items: list[str] = []
            i += 1
            while i < len(lines) and lines[i].strip():
                cur = lines[i]
                if len(cur) - len(cur.lstrip()) <= indent:
                    break
                if len(cur) - len(cur.lstrip()) == nxt_indent or not items:
                    items.append(cur.strip())
                else:
                    items[-1] += " " + cur.strip()
                i += 1
            out += ["", f"**{heading}**", ""] + [_item(t) for t in items] + [""]
            continue
        out.append(line)
        i += 1
    return "\n".join(out)


class InputsReturnsBlocks(Extension):
    """Rewrites every docstring's bare-heading blocks (`markdown_blocks`)."""

    def on_instance(self, *, node, obj, agent, **kwargs) -> None:
        if obj.docstring is not None:
            obj.docstring.value = markdown_blocks(obj.docstring.value)
