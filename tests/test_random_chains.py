"""Defaults feasible on any URDF (issue 12, point 5): a generated family of chains."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from ptpin.cli import main


def _link(name: str, mass: float, length: float) -> str:
    i = mass * length**2 / 12 + 1e-5
    return (
        f'<link name="{name}"><inertial><origin xyz="0 0 {length / 2}"/><mass value="{mass}"/>'
        f'<inertia ixx="{i}" iyy="{i}" izz="{1e-4 + mass * 1e-4}" ixy="0" ixz="0" iyz="0"/>'
        "</inertial></link>"
    )


def random_chain(seed: int) -> str:
    """A serial chain of 2-5 joints: revolute (range 0.05 rad to 2 pi), prismatic (0.05 to
    1 m), continuous (no limits), with or without effort limits, random axes, masses,
    lengths; the last link a small gripper finger on a short prismatic joint."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 6))
    parts = [f'<robot name="chain{seed}">', _link("base", 1.0, 0.05)]
    parent = "base"
    for j in range(n):
        last = j == n - 1
        kind = "prismatic" if last else str(rng.choice(["revolute", "prismatic", "continuous"]))
        length = float(rng.uniform(0.05, 0.4))
        mass = float(rng.uniform(0.05, 2.0)) if not last else 0.05
        axis = " ".join(str(x) for x in np.eye(3)[int(rng.integers(0, 3))].astype(int))
        effort = float(rng.choice([0.0, 300.0]))  # none, or room above gravity
        if kind == "revolute":
            span = float(np.exp(rng.uniform(math.log(0.05), math.log(2 * math.pi))))
        else:
            span = 0.05 if last else float(rng.uniform(0.05, 1.0))
        lo = -float(rng.uniform(0.2, 0.8)) * span
        limit = (
            f'<limit lower="{lo}" upper="{lo + span}" effort="{effort}" velocity="2.0"/>'
            if kind != "continuous"
            else f'<limit effort="{effort}" velocity="0"/>'
        )
        child = f"l{j}"
        parts += [
            _link(child, mass, length),
            f'<joint name="j{j}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="0 0 {length if j else 0.05}"/><axis xyz="{axis}"/>{limit}'
            f'<dynamics damping="{float(rng.choice([0.0, 0.1]))}"/></joint>',
        ]
        parent = child
    return "\n".join([*parts, "</robot>"])


@pytest.mark.parametrize("seed", range(4))
def test_track_runs_any_generated_chain_with_zero_violations(seed, tmp_path, capsys):
    urdf = tmp_path / f"chain{seed}.urdf"
    urdf.write_text(random_chain(seed))
    out = tmp_path / "run"
    code = main(
        [
            "track",
            "--robot",
            str(urdf),
            "--duration",
            "1.2",
            "--quiet",
            "--no-plots",
            "--out",
            str(out),
        ]
    )
    captured = capsys.readouterr()
    assert code == 0, captured.err + captured.out
    m = json.loads((out / "metrics.json").read_text())
    assert m["diverged"] is False
    assert m["bound_violations"] == 0
    assert m["position_limit_violations"] == 0 and m["velocity_limit_violations"] == 0
    assert max(m["time_to_enter_final_bound"]) <= m["T"]
