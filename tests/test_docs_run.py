"""The documentation runs as written: every code block of README.md and docs/**/*.md.

Each page's blocks run in order in a fresh folder of their own:

- a ``python`` block is written to a file and run as a script in a fresh
  interpreter (``python block.py``, as a user pasting it would), importing this
  checkout's ptpin;
- a ``bash`` / ``sh`` / ``console`` block runs in ``bash -e`` with ``ptpin`` and
  ``python`` on the ``PATH`` meaning this checkout's; it must hold a ``ptpin``
  command (anything else, an install or a build, is marked not to run);
- other blocks (``text``, ``toml``, directives) are data and do not run.

Markers, HTML comments on the lines just above a block's fence (invisible once
rendered), say what the docs want of the test:

- ``<!-- test: ARGS -->``: ARGS are appended to every ``ptpin`` command of the
  shell block (``<!-- test: --duration 0.5 -->``: a shorter run of the same
  command);
- ``<!-- test: continues the block above -->`` (python): the page's earlier
  python blocks run first in the same script, as the page reads;
- ``<!-- no-test: REASON -->``: the block does not run here, and REASON says why
  (``needs a robot``, ``installs into a venv``);
- ``<!-- file: NAME -->``: the block is a file the page's later blocks read,
  written as NAME into the page's folder before they run.
"""

from __future__ import annotations

import importlib.util
import os
import re
import shlex
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"

FENCE = re.compile(
    r"^(?P<fence>`{3,})(?P<lang>[^\s`]*)[^\n]*\n(?P<body>.*?)^(?P=fence)[ \t]*$", re.S | re.M
)
MARK = re.compile(r"^<!--\s*(?P<kind>test|no-test|file)\s*:\s*(?P<value>.*?)\s*-->\s*$")
LANGS = {"python": "python", "py": "python", "bash": "shell", "sh": "shell"}
LANGS["console"] = LANGS["shell"] = "shell"

#: Blocks another test runs as written in a fresh interpreter (or whose format another
#: check fixes, so that no marker may precede them): (page, first line) -> where.
ELSEWHERE = {
    ("README.md", "python3 -m venv .venv && .venv/bin/pip install . && .venv/bin/ptpin track"): (
        "the Quickstart installs into a fresh venv and runs the suite: .ci/run runs it as "
        "written (tests/test_readme.py checks its format)"
    ),
    ("README.md", "import numpy as np"): (
        "tests/test_readme.py runs every README python block alone in a fresh interpreter "
        "and checks what it prints"
    ),
    ("docs/howto/watch.md", "import ptpin"): (
        "tests/test_docs.py::test_the_watch_guide_writes_the_animation runs it in a fresh "
        "interpreter and checks run.html"
    ),
}

#: Pages with a block known to fail as written, and why; the test of such a page is an
#: expected failure until the page is mended (then it passes and the entry goes).
KNOWN_BROKEN: dict[str, str] = {}

#: Optional packages a block may need: (what the code mentions, the module to find).
OPTIONAL = (("meshcat", "meshcat"), ("ptpin.viz", "meshcat"), ("dask", "distributed"))


@dataclass
class Block:
    page: str
    line: int  # of the opening fence, 1-based
    lang: str  # "python", "shell" or the fence's own word (data)
    body: str
    marks: dict[str, str] = field(default_factory=dict)

    @property
    def where(self) -> str:
        return f"{self.page}:{self.line}"


def pages() -> list[str]:
    """README.md and every Markdown page of the docs (not the build, not copied notebooks)."""
    found = [p for p in DOCS.rglob("*.md") if "_build" not in p.parts]
    return ["README.md", *sorted(str(p.relative_to(ROOT)) for p in found)]


def blocks(page: str) -> list[Block]:
    """The fenced code blocks of ``page`` with the markers just above each."""
    text = (ROOT / page).read_text(encoding="utf-8")
    out = []
    for m in FENCE.finditer(text):
        line = text.count("\n", 0, m.start()) + 1
        lang = m.group("lang")
        marks: dict[str, str] = {}
        above = text[: m.start()].splitlines()
        while above and (mark := MARK.match(above[-1].strip())):
            marks.setdefault(mark.group("kind"), mark.group("value"))
            above.pop()
        out.append(Block(page, line, LANGS.get(lang, lang), m.group("body"), marks))
    return out


def _logical_lines(script: str) -> list[str]:
    """Shell lines with their backslash continuations joined."""
    return script.replace("\\\n", " ").splitlines()


def _is_ptpin(line: str) -> bool:
    words = line.split()
    return bool(words) and (words[0].endswith("ptpin") or words[:3] in (["python", "-m", "ptpin"],))


def with_test_args(script: str, args: str) -> str:
    """``script`` with ``args`` appended to each ``ptpin`` command (before a comment)."""
    lines = []
    for line in _logical_lines(script):
        if _is_ptpin(line.strip()):
            code, _, comment = line.partition(" #")
            line = f"{code.rstrip()} {args}" + (f"  #{comment}" if comment else "")
        lines.append(line)
    return "\n".join(lines) + "\n"


def _env(shims: Path) -> dict[str, str]:
    env = dict(os.environ, MPLBACKEND="Agg")
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT / "src"), env.get("PYTHONPATH")) if p)
    env["PATH"] = os.pathsep.join((str(shims), env.get("PATH", "")))
    return env


def _shims(folder: Path) -> Path:
    """``ptpin`` and ``python`` meaning this interpreter and this checkout."""
    folder.mkdir(exist_ok=True)
    for name, run in (("ptpin", "-m ptpin"), ("python", "")):
        shim = folder / name
        shim.write_text(f'#!/bin/sh\nexec {shlex.quote(sys.executable)} {run} "$@"\n')
        shim.chmod(0o755)
    return folder


def _missing_optional(block: Block) -> str | None:
    for mention, module in OPTIONAL:
        if mention in block.body and importlib.util.find_spec(module) is None:
            return module
    return None


def run_block(
    block: Block, cwd: Path, env: dict[str, str], before: str = ""
) -> subprocess.CompletedProcess:
    """Run one python or shell block in ``cwd`` (``before``: python run first in the script)."""
    if block.lang == "python":
        script = cwd / f"block_{Path(block.page).stem}_{block.line}.py"
        script.write_text(before + block.body, encoding="utf-8")
        cmd = [sys.executable, script.name]
    else:
        script = (
            with_test_args(block.body, block.marks["test"]) if "test" in block.marks else block.body
        )
        cmd = ["bash", "-e", "-o", "pipefail", "-c", script]
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=600)


def _same_as_earlier(block: Block) -> str | None:
    """Where an earlier page runs the same shell block with the same test args, if one
    does: the same command in a fresh folder, so it runs once."""
    if block.lang != "shell":
        return None
    key = (block.body.strip(), block.marks.get("test"))
    for page in pages():
        for b in blocks(page):
            if b.where == block.where:
                return None
            if (
                b.lang == "shell"
                and (b.body.strip(), b.marks.get("test")) == key
                and ("no-test" not in b.marks and not _elsewhere(b))
            ):
                return f"the same command as {b.where}, which runs"
    return None


def _elsewhere(block: Block) -> str | None:
    first = block.body.strip().splitlines()[0] if block.body.strip() else ""
    return next(
        (why for (p, s), why in ELSEWHERE.items() if p == block.page and first.startswith(s)), None
    )


def _runnable(page: str) -> list[Block]:
    return [b for b in blocks(page) if b.lang in ("python", "shell")]


def _skipped(block: Block) -> bool:
    return "no-test" in block.marks or bool(_elsewhere(block) or _same_as_earlier(block))


def _to_run(page: str) -> list[Block]:
    return [b for b in _runnable(page) if not _skipped(b)]


def _page_params() -> list:
    out = []
    for page in pages():
        if _to_run(page):
            marks = [pytest.mark.xfail(reason=KNOWN_BROKEN[page])] if page in KNOWN_BROKEN else []
            out.append(pytest.param(page, marks=marks))
    return out


def test_every_runnable_block_runs_or_says_why_not():
    """A shell block holds a ptpin command or a reason not to run; every reason says something."""
    problems = []
    for page in pages():
        for b in _runnable(page):
            reason = b.marks.get("no-test") or _elsewhere(b)
            if reason is not None:
                if len(reason.split()) < 3:
                    problems.append(f"{b.where}: no-test needs a reason, not {reason!r}")
                continue
            if b.lang == "shell" and not any(
                _is_ptpin(ln.strip()) for ln in _logical_lines(b.body)
            ):
                problems.append(f"{b.where}: a shell block without a ptpin command, and no no-test")
    for (page, first), _ in ELSEWHERE.items():
        hits = [b for b in _runnable(page) if b.body.strip().startswith(first)]
        if len(hits) != 1:
            problems.append(f"ELSEWHERE: {page} has {len(hits)} blocks starting {first!r}")
    problems += [f"KNOWN_BROKEN: no page {page}" for page in KNOWN_BROKEN if page not in pages()]
    assert not problems, "\n".join(problems)


def test_markers_are_read_as_written(tmp_path):
    """The parser: markers bind to the fence below them; args go to each ptpin command only."""
    page = tmp_path / "page.md"
    page.write_text(
        "text\n\n<!-- no-test: needs a robot -->\n```bash\nptpin track\n```\n\n"
        "<!-- file: a.csv -->\n````text\nt,q\n```\n````\n\n```python\nprint(1)\n```\n"
    )
    rel = os.path.relpath(page, ROOT)
    got = blocks(rel)
    assert [(b.lang, b.marks) for b in got] == [
        ("shell", {"no-test": "needs a robot"}),
        ("text", {"file": "a.csv"}),
        ("python", {}),
    ]
    assert got[1].body == "t,q\n```\n" and got[0].line == 4
    script = "pip install .\nptpin track --robot ur5 \\\n  --T 1   # one run\necho ptpin\n"
    assert with_test_args(script, "--duration 0.5") == (
        "pip install .\nptpin track --robot ur5    --T 1 --duration 0.5  # one run\necho ptpin\n"
    )


@pytest.mark.parametrize("page", _page_params())
def test_the_page_runs_as_written(page, tmp_path):
    """Every python and shell block of ``page``, in order, in one fresh folder."""
    env = _env(_shims(tmp_path / ".shims"))
    work = tmp_path / "work"
    work.mkdir()
    failures, ran, earlier = [], 0, ""
    for b in blocks(page):
        if "file" in b.marks:
            (work / b.marks["file"]).write_text(b.body, encoding="utf-8")
            continue
        if b.lang not in ("python", "shell") or _skipped(b):
            continue
        if _missing_optional(b) is not None:
            continue  # an optional extra this install does not have
        continues = b.lang == "python" and b.marks.get("test", "").startswith("continues")
        proc = run_block(b, work, env, before=earlier if continues else "")
        if b.lang == "python":
            earlier += b.body + "\n"
        ran += 1
        if proc.returncode != 0:
            failures.append(f"{b.where} exited {proc.returncode}:\n{proc.stderr[-2500:]}")
    if not ran and not failures:
        pytest.skip(f"{page}: every block needs an optional extra not installed here")
    assert not failures, "\n\n".join(failures)
