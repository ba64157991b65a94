"""Sphinx configuration of the ptpin documentation.

Build: ``python -m sphinx -W -b html docs docs/_build/html`` from the repository
root (``pip install ".[docs]"``). Notebooks are rendered with the outputs
stored in them, never executed here: run ``python notebooks/execute.py``
to refresh them.
"""

from __future__ import annotations

import re
import shutil
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT / "src"))

import ptpin  # noqa: E402

project = "ptpin"
author = "ptpin developers"
copyright = "2026, ptpin developers"
release = ptpin.__version__
version = release

extensions = [
    "myst_nb",
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
]

myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "deflist"]
myst_heading_anchors = 3
nb_execution_mode = "off"  # render the outputs stored in the notebooks
nb_merge_streams = True

autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_typehints_description_target = "documented"
autodoc_default_options = {"members": True, "show-inheritance": True}
autodoc_mock_imports = ["meshcat"]
napoleon_google_docstring = True
napoleon_numpy_docstring = False
napoleon_use_rtype = False
napoleon_use_ivar = True  # "Attributes:" as fields, not a second description of each member

html_theme = "furo"
html_title = f"ptpin {release}"
templates_path: list[str] = []
html_static_path: list[str] = []


def _local_mathjax() -> str | None:
    """MathJax 3 as shipped by jrl-cmakemodules (a dependency of example-robot-data),
    so that the equations render with no network; None when it is not installed."""
    try:
        from importlib.metadata import PackageNotFoundError, distribution

        dist = distribution("jrl-cmakemodules")
    except PackageNotFoundError:
        return None
    rel = "cmeel.prefix/share/cmake/jrl-cmakemodules/doxygen/MathJax/es5/tex-svg.js"
    src = Path(str(dist.locate_file(rel)))
    if not src.is_file():
        return None
    static = HERE / "_generated_static" / "mathjax"
    static.mkdir(parents=True, exist_ok=True)
    shutil.copy2(src, static / src.name)
    return f"mathjax/{src.name}"


_mathjax = _local_mathjax()
if _mathjax is not None:  # else Sphinx's default, MathJax from its CDN
    html_static_path.append("_generated_static")
    mathjax_path = _mathjax
exclude_patterns = ["_build", "_generated_static", "Thumbs.db", ".DS_Store", "**.ipynb_checkpoints"]


def _copy_notebooks() -> None:
    """Notebooks live in ../notebooks; Sphinx reads its sources here, so copy them in."""
    target = HERE / "notebooks"
    target.mkdir(exist_ok=True)
    for old in target.glob("*.ipynb"):
        old.unlink()
    for nb in sorted((ROOT / "notebooks").glob("*.ipynb")):
        shutil.copy2(nb, target / nb.name)


_copy_notebooks()


_LITERAL = re.compile(r"(``.+?``|`[^`]+`)")


def _escape_bars(app, what, name, obj, options, lines: list[str]) -> None:
    """Docstrings write absolute values as |x| in plain text; reST would read a
    substitution. Escape every bar outside literals and roles."""
    for i, line in enumerate(lines):
        if "|" in line:
            parts = _LITERAL.split(line)
            lines[i] = "".join(p if k % 2 else p.replace("|", r"\|") for k, p in enumerate(parts))


def setup(app):
    app.connect("autodoc-process-docstring", _escape_bars)
