"""Execute the notebooks top to bottom and store their outputs in place.

Usage, from the repository root::

    python notebooks/execute.py                 # every notebook
    python notebooks/execute.py 01 05           # those whose names start so

Each notebook runs headless (``PTPIN_HEADLESS=1``: parameter widgets draw
their static sweep, so the stored notebook shows figures without a kernel),
in a temporary working folder, with a fresh kernel that imports this
checkout's ``src/ptpin`` (put first on ``PYTHONPATH``). The stored outputs
are what the documentation site renders.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def execute(path: Path, timeout: int = 600) -> float:
    """Run one notebook and write it back with its outputs; return the time taken [s]."""
    import nbclient
    import nbformat

    nb = nbformat.read(path, as_version=4)
    start = time.perf_counter()
    with tempfile.TemporaryDirectory() as work:
        client = nbclient.NotebookClient(
            nb, timeout=timeout, kernel_name="python3", resources={"metadata": {"path": work}}
        )
        client.execute()
    for cell in nb.cells:  # keep the stored notebooks free of run-specific metadata
        cell.get("metadata", {}).pop("execution", None)
    nbformat.write(nb, path)
    return time.perf_counter() - start


def main(argv: list[str]) -> int:
    os.environ["PTPIN_HEADLESS"] = "1"
    os.environ["MPLBACKEND"] = "Agg"
    src = str(HERE.parent / "src")
    os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (src, os.environ.get("PYTHONPATH")) if p)
    notebooks = sorted(HERE.glob("*.ipynb"))
    if argv:
        notebooks = [p for p in notebooks if any(p.name.startswith(a) for a in argv)]
        if not notebooks:
            print(f"no notebook in {HERE} starts with {argv}", file=sys.stderr)
            return 2
    for path in notebooks:
        print(f"{path.name}: {execute(path):.1f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
