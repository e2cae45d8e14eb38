"""MkDocs hook: the API pages list every public name of `dockhomotopy/__init__.py`.

An API page holds its prose and a marker line, `<!-- public-api: GROUP -->`, which this hook
replaces with one `::: dockhomotopy.NAME` block per public name of that group, in the order
`__init__.py` imports them. A name's group is the private module it is imported from (see
`GROUPS`); a module in no group goes to `CATCH_ALL`. So a name that is added, renamed or
moved between private modules shows up on a page without editing the docs, and mkdocstrings
always documents it under its public path, `dockhomotopy.NAME`.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

# First matching prefix of the module a name is imported from (relative to the package).
GROUPS = {
    "_homotopy": "tracker",
    "_ocp": "formulation",
    "_robots": "formulation",
    "_targets": "formulation",
    "_orbital": "formulation",
    "_examples": "examples",
}
CATCH_ALL = "solving"

_MARKER = re.compile(r"^<!-- public-api: ([a-z_]+) -->$", re.MULTILINE)


def public_names(init: Path) -> list[tuple[str, str]]:
    """(name, module) for each public name that `init` re-exports, in import order.

    `module` is the relative module it comes from (`"_homotopy._batch"`); a public name
    bound at the top level of `init` itself has module `""`.
    """
    names: list[tuple[str, str]] = []
    for node in ast.parse(init.read_text(encoding="utf-8")).body:
        # `from . import plot` binds a submodule, which has a page of its own.
        if isinstance(node, ast.ImportFrom) and node.level == 1 and node.module:
            names += [(alias.asname or alias.name, node.module) for alias in node.names]
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            names += [(t.id, "") for t in targets if isinstance(t, ast.Name)]
        elif isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            names.append((node.name, ""))
    return [(n, m) for n, m in names if not n.startswith("_")]


def group_of(module: str) -> str:
    """The API page group of a name imported from `module`."""
    top = module.split(".")[0]
    return GROUPS.get(top, CATCH_ALL)


def blocks(init: Path) -> dict[str, str]:
    """Group -> the Markdown of its `:::` blocks."""
    out: dict[str, list[str]] = {}
    for name, module in public_names(init):
        out.setdefault(group_of(module), []).append(f"::: dockhomotopy.{name}\n")
    return {group: "\n---\n\n".join(items) for group, items in out.items()}


def on_page_markdown(markdown, page, config, files):
    if not _MARKER.search(markdown):
        return markdown
    init = Path(config["config_file_path"]).parent / "dockhomotopy" / "__init__.py"
    found = blocks(init)

    def expand(match):
        group = match.group(1)
        if group not in set(GROUPS.values()) | {CATCH_ALL}:
            raise ValueError(f"{page.file.src_path}: unknown public-api group {group!r}")
        return found.get(group, "*No public names in this group.*\n")

    return _MARKER.sub(expand, markdown)
