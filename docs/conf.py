"""Sphinx configuration of the swarm_env documentation site.

Build: ``sphinx-build -W --keep-going docs docs/_build`` (extra ``docs``). Pages are MyST
Markdown; the API reference comes from the docstrings (autodoc, autosummary, napoleon for the
Google style). The results pages include the Markdown reports under ``results/``, so every
table exists once.
"""

from __future__ import annotations

import importlib.util
import os
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
# Importing the packages for autodoc must not open windows or pick a GUI backend.
os.environ.setdefault("MPLBACKEND", "Agg")

project = "swarm_env"
author = "swarm_env contributors"
copyright = "swarm_env contributors"

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
]

source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
root_doc = "index"
exclude_patterns = ["_build"]
templates_path = ["_templates"]

html_theme = "furo"
html_title = "swarm_env"
html_static_path: list[str] = []

# MyST: $...$ and $$...$$ for the seed's equations, ::: fences, anchors for in-page links.
myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "deflist"]
myst_heading_anchors = 3

autosummary_generate = True
autosummary_imported_members = False
# Each object is documented once, in the module that defines it: a package's ``__all__``
# re-exports would otherwise give every name two targets.
autodoc_default_options = {"members": True, "show-inheritance": True, "ignore-module-all": True}
autodoc_member_order = "bysource"
autodoc_typehints = "description"
napoleon_google_docstring = True
napoleon_numpy_docstring = False
napoleon_attr_annotations = True

# The optional extras (rl, torchrl, benchmarl, cluster) are installed where the docs are built
# in CI; elsewhere a module that needs one which is absent is documented against a mock.
OPTIONAL_IMPORTS = (
    "torch",
    "torchrl",
    "tensordict",
    "benchmarl",
    "stable_baselines3",
    "sb3_contrib",
    "tensorboard",
    "ray",
)
autodoc_mock_imports = [name for name in OPTIONAL_IMPORTS if importlib.util.find_spec(name) is None]

# Docstrings follow Gymnasium's convention for the environment page: ``## Heading`` lines and
# Markdown pipe tables, which read well in ``help()``. reStructuredText has neither, so they are
# turned into rubrics and list-tables before the docstring is parsed.
_HEADING = re.compile(r"^(\s*)#{2,4} (\S.*)$")
_TABLE_ROW = re.compile(r"^(\s*)\|.*\|\s*$")
_SEPARATOR = re.compile(r"^\s*\|(\s*:?-{3,}:?\s*\|)+\s*$")


def _cells(row: str) -> list[str]:
    """The cells of a pipe-table row; a pipe inside a double-backtick literal (``|p - goal|``) is text."""
    inner = row.strip()[1:-1]
    cells, current, literal, i = [], "", False, 0
    while i < len(inner):
        if inner.startswith("``", i):
            literal = not literal
            current += "``"
            i += 2
            continue
        if inner[i] == "|" and not literal:
            cells.append(current.strip())
            current = ""
        else:
            current += inner[i]
        i += 1
    cells.append(current.strip())
    return cells


def markdown_blocks_to_rst(lines: list[str]) -> list[str]:
    """Rewrite ``## Heading`` lines as rubrics and pipe tables as list-tables."""
    out: list[str] = []
    i = 0
    while i < len(lines):
        heading = _HEADING.match(lines[i])
        if heading:
            out += [f"{heading.group(1)}.. rubric:: {heading.group(2)}", ""]
            i += 1
            continue
        row = _TABLE_ROW.match(lines[i])
        if row and i + 1 < len(lines) and _SEPARATOR.match(lines[i + 1]):
            indent = row.group(1)
            rows = [_cells(lines[i])]
            i += 2
            while i < len(lines) and _TABLE_ROW.match(lines[i]):
                rows.append(_cells(lines[i]))
                i += 1
            out += [f"{indent}.. list-table::", f"{indent}   :header-rows: 1", ""]
            for cells in rows:
                for k, cell in enumerate(cells):
                    out.append(f"{indent}   {'* -' if k == 0 else '  -'} {cell}")
            out.append("")
            continue
        out.append(lines[i])
        i += 1
    return out


# napoleon reads a one-line attribute docstring "A: B" as type A and text B; a settings
# field's docstring is prose ("Target of cost (26): the geodesic carrot ..."), its type comes
# from the annotation. The text as written is kept, taken before napoleon runs.
_ATTRIBUTE_KINDS = ("attribute", "data", "property")
_written: dict[str, list[str]] = {}


def _has_type(lines: list[str]) -> bool:
    return any(line.startswith(":type: ") for line in lines)


def _keep_written(app, what, name, obj, options, lines: list[str]) -> None:
    if what in _ATTRIBUTE_KINDS:
        _written[name] = list(lines)


def _process_docstring(app, what, name, obj, options, lines: list[str]) -> None:
    written = _written.pop(name, None)
    if written is not None and _has_type(lines) and not _has_type(written):
        lines[:] = written
    lines[:] = markdown_blocks_to_rst(lines)


def _skip_member(app, what, name, obj, skip: bool, options) -> bool | None:
    """Skip a named tuple's field accessors: the class's ``Attributes`` section documents them."""
    if (getattr(obj, "__doc__", None) or "").startswith("Alias for field number"):
        return True
    return None


def setup(app) -> None:
    """Register the docstring hooks around napoleon's (priority 500)."""
    app.connect("autodoc-process-docstring", _keep_written, priority=400)
    app.connect("autodoc-process-docstring", _process_docstring, priority=600)
    app.connect("autodoc-skip-member", _skip_member)
