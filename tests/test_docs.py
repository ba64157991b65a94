"""The documentation site builds with warnings as errors and documents the whole API.

One build (about 15 s: notebooks are rendered from their stored outputs, not run).
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

import ptpin

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    """The docs built as HTML by Sphinx (warnings are errors). Under pytest-xdist the
    controlling process builds it once for every worker (conftest ``DOCS_SITE``)."""
    pytest.importorskip("sphinx")
    pytest.importorskip("myst_nb")
    shared = os.environ.get("PTPIN_TEST_DOCS_SITE")
    if shared:
        out = Path(shared)
        deadline = time.monotonic() + 600
        while not (out / "rc").exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        rc = (out / "rc").read_text() if (out / "rc").exists() else "timed out"
        log = (out / "log").read_text() if (out / "log").exists() else ""
        assert rc == "0", f"sphinx failed ({rc}):\n{log}"
        return out / "html"
    from conftest import sphinx_command

    out = tmp_path_factory.mktemp("site")
    proc = subprocess.run(
        sphinx_command(out), capture_output=True, text=True, timeout=600, cwd=ROOT
    )
    assert proc.returncode == 0, f"sphinx failed:\n{proc.stdout}\n{proc.stderr}"
    return out / "html"


def _text(path: Path) -> str:
    return path.read_text(encoding="utf-8")


def test_every_public_name_has_an_api_entry(site):
    pages = "".join(_text(p) for p in (site / "api").glob("*.html"))
    ids = set(re.findall(r'id="(?:module-)?(ptpin\.[\w.]+)"', pages))
    missing = [name for name in ptpin.__all__ if f"ptpin.{name}" not in ids]
    assert not missing, f"names in ptpin.__all__ without an API entry: {missing}"


def test_the_realtime_module_is_documented(site):
    import ptpin.realtime as rt

    page = _text(site / "api" / "realtime.html")
    for name in rt.__all__:
        assert f'id="ptpin.realtime.{name}"' in page, name


def test_concepts_render_the_laws_as_math(site):
    page = _text(site / "concepts.html")
    # MathJax display blocks for the laws, cited by the paper's equation numbers
    assert page.count('class="math') >= 10
    for law in ("(3)", "(7)", "(10)", "(16)", "(22)"):
        assert law in page
    assert "k_p" in page and "k_d" in page  # the linearised gains after T


def _has_images(nb_path: Path) -> bool:
    nb = json.loads(nb_path.read_text(encoding="utf-8"))
    return any(
        "image/png" in o.get("data", {})
        for c in nb["cells"]
        if c["cell_type"] == "code"
        for o in c.get("outputs", [])
    )


def test_notebooks_are_rendered_with_their_stored_figures(site):
    notebooks = sorted((ROOT / "notebooks").glob("*.ipynb"))
    with_figures = [nb for nb in notebooks if _has_images(nb)]
    assert {nb.stem[:2] for nb in with_figures} == {"01", "02", "03", "04", "05"}
    for nb in notebooks:
        page = site / "notebooks" / f"{nb.stem}.html"
        assert page.is_file(), nb.name
        if nb in with_figures:
            assert "<img" in _text(page), f"{nb.name}: stored figures not rendered"


def test_guides_benchmarks_and_results_are_there(site):
    for guide in ("urdf", "controller", "trajectory-csv", "dask", "realtime", "watch"):
        assert (site / "howto" / f"{guide}.html").is_file()
    assert "scaling.png" in _text(site / "benchmarks.html")
    assert (site / "_images" / "scaling.png").is_file()
    assert "computed-torque" in _text(site / "results.html")


def _blocks(page: str, lang: str) -> list[str]:
    text = (ROOT / "docs" / page).read_text(encoding="utf-8")
    return re.findall(rf"```{lang}\n(.*?)```", text, re.S)


def _max_error_after_T(ns: dict) -> float:
    if "run" in ns:
        return max(ns["run"].metrics["max_abs_e1_after_T"])
    return max(ns["ptpin"].metrics.summary(ns["result"], T=1.0)["max_abs_e1_after_T"])


# what each guide claims of its example: the largest error after T [rad]
GUIDES = {
    "getting-started.md": 0.01,  # Panda, unknown 1.5 kg payload, disturbance: inside eta_T
    "howto/controller.md": 0.2,  # computed torque with an unknown 2 kg payload: it works, coarsely
    "howto/trajectory-csv.md": 0.001,  # UR5 started on the CSV path
}


@pytest.mark.parametrize("page", sorted(GUIDES))
def test_the_guides_python_examples_run_as_written(page, tmp_path, monkeypatch):
    """The examples run as written (the CSV guide's table is its path.csv) and do what they say."""
    monkeypatch.chdir(tmp_path)
    tables = _blocks(page, "text")
    if tables:
        (tmp_path / "path.csv").write_text(tables[0], encoding="utf-8")
    ns: dict = {}
    code = _blocks(page, "python")
    assert code
    for block in code:
        exec(compile(block, f"{page} example", "exec"), ns)
    error = _max_error_after_T(ns)
    assert 0.0 < error < GUIDES[page]


def test_the_watch_guide_writes_the_animation(tmp_path):
    """docs/howto/watch.md's example, run alone in a fresh interpreter, writes run.html."""
    pytest.importorskip("meshcat")
    (code,) = _blocks("howto/watch.md", "python")
    env = dict(os.environ, MPLBACKEND="Agg")
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT / "src"), env.get("PYTHONPATH")) if p)
    proc = subprocess.run(
        [sys.executable, "-c", code],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    html = tmp_path / "run.html"
    assert proc.stdout.strip().endswith("run.html") and html.stat().st_size > 1e5
