"""The README is executable: every Python block runs on its own in a fresh
interpreter and does what it says; its install lines work from a checkout."""

from __future__ import annotations

import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
BLOCKS = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


def _run_alone(code: str, cwd: Path) -> subprocess.CompletedProcess:
    """``code`` in a fresh interpreter, importing this checkout's ptpin."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "src"), env.get("PYTHONPATH", "")])
    env["MPLBACKEND"] = "Agg"
    return subprocess.run(
        [sys.executable, "-c", code], cwd=cwd, env=env, capture_output=True, text=True, timeout=300
    )


#: Printed after the first block, in the same run: what the example's result holds.
CHECK = "\nprint(len(result), result.stop_contact.any())\n"


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Each README Python block run once, alone, in its own empty folder (the first
    one followed by :data:`CHECK`, which prints after everything the block prints)."""
    out = []
    for i, code in enumerate(BLOCKS):
        folder = tmp_path_factory.mktemp(f"block{i + 1}")
        if "ptpin.viz" in code and importlib.util.find_spec("meshcat") is None:
            out.append((code, folder, None))
            continue
        out.append((code, folder, _run_alone(code + CHECK if i == 0 else code, folder)))
    return out


def test_every_python_block_runs_on_its_own_in_a_fresh_interpreter(runs):
    assert len(runs) >= 1, "README has the Python example"
    for i, (_, _, proc) in enumerate(runs):
        if proc is None:
            continue  # needs the viz extra
        assert proc.returncode == 0, f"README python block {i + 1} failed:\n{proc.stderr[-3000:]}"


def test_python_example_does_what_it_says(runs):
    _, _, proc = runs[0]
    assert proc.returncode == 0
    *printed, checked = proc.stdout.strip().splitlines()
    errors = np.array(eval(" ".join(printed).replace("array", "")))
    assert errors.shape == (7,) and np.all(errors < 0.05)  # inside eta_T of every joint
    assert checked == "3000 False"  # 3 s at 1 ms, no stop hit


def test_readme_states_the_docs_build_and_its_links_exist():
    """The README gets out of the way: it names the docs build and every relative link resolves."""
    text = README.read_text()
    assert "python -m sphinx -W -b html docs docs/_build/html" in text
    links = re.findall(r"\]\(((?!https?://|#)[^)#\s]+)(?:#[^)]*)?\)", text)
    assert any(link.startswith("docs/") for link in links)
    missing = [link for link in links if not (ROOT / link).exists()]
    assert not missing, f"README links to missing files: {missing}"


def test_install_lines_work_from_a_checkout():
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib

    text = README.read_text()
    assert not re.search(r"pip install \S*ptpin\[", text), "ptpin is not on the index"
    extras = set(
        tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    )
    named = {
        x for group in re.findall(r'pip install "\.\[([a-z,]+)\]"', text) for x in group.split(",")
    }
    assert {"viz", "sim", "test"} <= named and named <= extras
    assert "mujoco" in " ".join(
        tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"][
            "sim"
        ]
    )


def test_quickstart_is_two_commands_and_ci_runs_the_second():
    text = README.read_text()
    block = re.search(r"## Quickstart\n\n```bash\n(.*?)```", text, flags=re.S)
    assert block is not None
    lines = [ln for ln in block.group(1).splitlines() if ln.strip()]
    assert len(lines) == 2
    assert "ptpin track" in lines[0] and "pytest" in lines[1]
    ci = (README.parent / ".ci" / "run").read_text()
    assert "sed -n 2p" in ci  # .ci/run executes exactly the second line
