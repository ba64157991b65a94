"""Instructions of one closed-loop step against one bare ``pin.aba`` call, counted by callgrind.

The cases of ``step_cost.py`` (same functions, same arguments), each run
under ``valgrind --tool=callgrind`` at two lengths, N/2 and N steps: the
instructions per step are the difference of the two counts divided by N/2
(what a run costs once, its set-up, the model's text, the result, cancels
out; ``fixed_instructions`` reports it), and the same for N/2 and N bare
``pin.aba`` calls from Python. ``ratio`` = instructions per step / per
``pin.aba`` call. A count does not move with the machine's load (two runs
agree to a few hundred instructions per step); it weighs every instruction
alike (a ``sin`` as much as an add, a ``rep stos`` per byte), so it is the
wall-time ratio's noise-free companion, not its equal.

Each measured run is preceded by one unmeasured run of the same case (imports,
caches, first-call set-up done), with Python's garbage collector off around it;
only the measured runs are instrumented (``--instr-atstart=no`` and client
requests from a small helper compiled from ``valgrind/callgrind.h``).

Records (one JSON line each with ``--json``): the keys of ``step_cost.py``
with ``instructions_per_step``, ``aba_instructions``, ``fixed_instructions``,
``ratio`` and ``ratio_with_fixed`` (the whole run of N steps, its fixed cost
spread over them, as ``step_cost.py`` times it, over one ``pin.aba`` call),
and for the user's controller ``ratio_to_hand_loop``.

    python benchmarks/step_instructions.py [--robot panda] [--steps 2000] [--json]
        [--no-compiled] [--compositions] [--only ptc]  (controllers whose name starts so)

Needs valgrind (with its headers, ``valgrind/callgrind.h``) and a C compiler.
"""

from __future__ import annotations

import argparse
import gc
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

_HELPER = r"""
#include <valgrind/callgrind.h>
void cg_start(void) { CALLGRIND_START_INSTRUMENTATION; CALLGRIND_ZERO_STATS; }
void cg_stop(const char* name) { CALLGRIND_DUMP_STATS_AT(name); CALLGRIND_STOP_INSTRUMENTATION; }
"""


def _helper(folder: Path) -> Path:
    """The client-request helper (``cg_start``, ``cg_stop(name)``), compiled into ``folder``."""
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if cc is None or shutil.which("valgrind") is None:
        raise SystemExit("step_instructions.py needs valgrind and a C compiler (cc)")
    src, lib = folder / "cg.c", folder / "libcg.so"
    src.write_text(_HELPER)
    proc = subprocess.run([cc, "-O1", "-shared", "-fPIC", str(src), "-o", str(lib)],
                          capture_output=True, text=True)  # fmt: skip
    if proc.returncode != 0:
        raise SystemExit(
            f"cannot compile the callgrind helper (valgrind/callgrind.h?):\n{proc.stderr}"
        )
    return lib


def _child(args: argparse.Namespace) -> None:
    """Under callgrind: every case at N/2 and N steps, one dump each, named ``case@steps``."""
    import ctypes

    from _common import panda_case
    from step_cost import bare_aba, cases

    from ptpin import fast

    cg = ctypes.CDLL(args.helper)
    robot, q0, ref = panda_case(args.robot)
    dt, compiled = 1e-3, not args.no_compiled
    by_steps = {}
    for n in (args.steps // 2, args.steps):
        fns = cases(robot, q0, ref, n, dt, compiled, args.compositions)
        fns = {k: f for k, f in fns.items() if k[1].startswith(tuple(args.only or ("",)))}
        fns[("aba", "")] = lambda n=n: bare_aba(robot, n)
        by_steps[n] = fns
    if compiled and fast.available():
        fast.build()
    for key in by_steps[args.steps]:
        for n, fns in by_steps.items():
            fns[key]()  # unmeasured: first-call set-up, caches
            gc.collect()
            gc.disable()
            cg.cg_start()
            fns[key]()
            cg.cg_stop(f"{key[0]}/{key[1]}@{n}".encode())
            gc.enable()


_TRIGGER = "desc: Trigger: Client Request: "


def _counts(folder: Path) -> dict[tuple[str, int], int]:
    """(case, steps) -> instructions, from the dumps' trigger names and summaries."""
    out = {}
    for dump in folder.glob("cg.out.*"):
        name = total = None
        for line in dump.read_text(errors="replace").splitlines()[:40]:
            if line.startswith(_TRIGGER):
                name = line.removeprefix(_TRIGGER).strip()
            elif line.startswith("summary: "):
                total = int(line.split()[1])
        if name and total is not None and "@" in name:
            case, steps = name.rsplit("@", 1)
            out[(case, int(steps))] = total
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default="panda")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--json", action="store_true")
    ap.add_argument(
        "--no-compiled", action="store_true", help="the Python and hand-loop records only"
    )
    ap.add_argument(
        "--compositions", action="store_true", help="also the compiled ptc with one part changed"
    )
    ap.add_argument("--only", action="append", help="only the cases whose controller starts so")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--helper", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        return _child(args)
    from _common import emit
    from step_cost import TARGET_OTHER, TARGETS

    from ptpin import fast

    if not args.no_compiled and fast.available():
        fast.build(verbose=not args.json)  # outside valgrind: the cached kernel
    folder = Path(tempfile.mkdtemp(prefix="ptpin-callgrind-"))
    try:
        helper = _helper(folder)
        child = [a for a in sys.argv[1:] if a != "--json"]
        command = [
            "valgrind", "--tool=callgrind", "--instr-atstart=no",
            f"--callgrind-out-file={folder / 'cg.out'}", sys.executable, __file__,
            *child, "--child", f"--helper={helper}",
        ]  # fmt: skip
        env = {**os.environ, "PYTHONHASHSEED": "0"}
        proc = subprocess.run(command, capture_output=True, text=True, env=env)
        if proc.returncode != 0:
            raise SystemExit(f"the run under callgrind failed:\n{proc.stderr[-4000:]}")
        counts = _counts(folder)
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    half, full = args.steps // 2, args.steps

    def per_step(case: str) -> tuple[float, float]:
        a, b = counts[(case, half)], counts[(case, full)]
        step = (b - a) / (full - half)
        return step, b - step * full

    aba, _ = per_step("aba/")
    cases = sorted({c for c, _ in counts if c != "aba/"}, key=lambda c: (c.split("/")[0], c))
    hand = (
        per_step("hand-loop/computed-torque")[0] if "hand-loop/computed-torque" in cases else None
    )
    for case in cases:
        step, fixed = per_step(case)
        backend, _, rest = case.partition("/")
        controller, _, reference = rest.partition("/")
        record = {
            "benchmark": "step_instructions",
            "backend": backend,
            "controller": controller,
            "reference": reference or "sinusoid",
            "robot": args.robot,
            "steps": full,
            "instructions_per_step": round(step),
            "aba_instructions": round(aba),
            "fixed_instructions": round(fixed),
            "ratio": round(step / aba, 3),
            "ratio_with_fixed": round(counts[(case, full)] / full / aba, 3),
        }
        if backend == "compiled":
            record["target_ratio"] = TARGETS.get(controller, TARGET_OTHER)
        if controller == "user-computed-torque" and hand:
            record.update(ratio_to_hand_loop=round(step / hand, 3), target_ratio_to_hand_loop=1.3)
        emit(record, args.json)


if __name__ == "__main__":
    main()
