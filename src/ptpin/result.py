"""Simulation results: plain arrays, saved as npz or CSV. Plots and metrics
are functions of a result (:mod:`ptpin.plots`, :mod:`ptpin.metrics`)."""

from __future__ import annotations

import contextlib
import csv
import json
import os
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ConfigurationError, OutputExistsError

__all__ = ["SimulationResult", "atomic_write"]


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike[str], *, overwrite: bool = True) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it is renamed onto ``path``.

    A reader never sees a half-written file, and an interrupted write leaves
    the old file (if any) as it was and no temporary file behind.

    Raises:
        OutputExistsError: ``path`` exists and ``overwrite`` is False.
    """
    path = Path(path)
    if not overwrite and path.exists():
        raise OutputExistsError(f"{str(path)!r} exists; refusing to overwrite it")
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_ARRAYS = (
    "t",
    "q",
    "v",
    "ddq",
    "q_ref",
    "v_ref",
    "a_ref",
    "tau_cmd",
    "tau",
    "saturated",
    "disturbance",
)


@dataclass
class SimulationResult:
    """What one run logged, one row per logged control instant.

    Attributes:
        t: Times [s], shape (N,).
        q: Configurations, shape (N, nq).
        v: Joint velocities [rad/s], shape (N, nv).
        ddq: Joint accelerations at the sample [rad/s²], shape (N, nv).
        q_ref, v_ref, a_ref: Reference position, velocity, acceleration (N, nv).
        tau_cmd: Torque the controller asked for [N·m], (N, nv).
        tau: Torque applied after effort saturation [N·m], (N, nv).
        saturated: Where the command was clipped, bool (N, nv).
        disturbance: External disturbance tau_d [N·m], (N, nv).
        joint_pos: Joint positions (angles; continuous joints wrapped), (N, nv).
        error: Tracking error e1 = q - q_ref (wrapped on continuous joints), (N, nv).
        internals: Whatever the controller reported, each (N, ...).
        meta: Plain data about the run (robot, joint names, dt, integrator...).
    """

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    ddq: np.ndarray
    q_ref: np.ndarray
    v_ref: np.ndarray
    a_ref: np.ndarray
    tau_cmd: np.ndarray
    tau: np.ndarray
    saturated: np.ndarray
    disturbance: np.ndarray
    joint_pos: np.ndarray
    error: np.ndarray
    internals: dict[str, np.ndarray] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def joint_names(self) -> list[str]:
        """Names of the velocity coordinates."""
        return list(self.meta.get("joint_names", [f"j{i}" for i in range(self.v.shape[1])]))

    @property
    def saturated_fraction(self) -> np.ndarray:
        """Fraction of samples in which each joint's command was clipped."""
        if len(self) == 0:
            return np.zeros(self.v.shape[1])
        return self.saturated.mean(axis=0)

    def truncated(self, n: int) -> SimulationResult:
        """The first ``n`` samples (a copy)."""
        kw = {k: getattr(self, k)[:n].copy() for k in (*_ARRAYS, "joint_pos", "error")}
        return SimulationResult(
            **kw,
            internals={k: a[:n].copy() for k, a in self.internals.items()},
            meta=dict(self.meta),
        )

    # ---- persistence -----------------------------------------------------
    def save(self, path: str | os.PathLike[str], *, overwrite: bool = True) -> Path:
        """Write the result to a compressed ``.npz`` file (atomically) and return its path.

        Raises:
            OutputExistsError: The file exists and ``overwrite`` is False.
        """
        path = Path(path)
        path = path if path.suffix == ".npz" else path.with_name(path.name + ".npz")
        arrays = {k: getattr(self, k) for k in (*_ARRAYS, "joint_pos", "error")}
        arrays.update({f"internal__{k}": a for k, a in self.internals.items()})
        arrays["meta_json"] = np.array(json.dumps(self.meta, default=_jsonable))
        with atomic_write(path, overwrite=overwrite) as tmp, tmp.open("wb") as fh:
            np.savez_compressed(fh, **arrays)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> SimulationResult:
        """Read a result written by :meth:`save`."""
        with np.load(path, allow_pickle=False) as f:
            kw = {k: f[k] for k in (*_ARRAYS, "joint_pos", "error")}
            internals = {
                k[len("internal__") :]: f[k] for k in f.files if k.startswith("internal__")
            }
            meta = json.loads(str(f["meta_json"]))
        return cls(**kw, internals=internals, meta=meta)

    def to_csv(self, path: str | os.PathLike[str], *, overwrite: bool = True) -> Path:
        """Write one row per sample, one column per scalar signal (atomically:
        an interrupted write leaves no partial file).

        Raises:
            OutputExistsError: The file exists and ``overwrite`` is False.

        Columns: ``t``, then ``<signal>[<joint>]`` for the joint signals and
        ``<internal>[<i>]`` for the controller's internals (flattened).
        """
        path = Path(path)
        names = self.joint_names
        cols: list[tuple[str, np.ndarray]] = [("t", self.t)]
        for key in (
            "joint_pos",
            "q_ref",
            "error",
            "v",
            "v_ref",
            "ddq",
            "tau_cmd",
            "tau",
            "disturbance",
        ):
            arr = getattr(self, key)
            cols += [(f"{key}[{names[j]}]", arr[:, j]) for j in range(arr.shape[1])]
        cols += [
            (f"saturated[{names[j]}]", self.saturated[:, j].astype(int)) for j in range(len(names))
        ]
        for key, arr in self.internals.items():
            flat = arr.reshape(len(self), -1)
            labels = (
                names if flat.shape[1] == len(names) else [str(i) for i in range(flat.shape[1])]
            )
            cols += [(f"{key}[{labels[j]}]", flat[:, j]) for j in range(flat.shape[1])]
        with atomic_write(path, overwrite=overwrite) as tmp, tmp.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow([c[0] for c in cols])
            data = (
                np.column_stack([np.asarray(c[1], dtype=float) for c in cols]) if len(self) else []
            )
            w.writerows(np.asarray(row).tolist() for row in data)
        return path

    def internal(self, name: str) -> np.ndarray:
        """One of the controller's logged internals.

        Raises:
            ConfigurationError: No internal of that name was logged (lists those that were).
        """
        if name not in self.internals:
            raise ConfigurationError(
                f"no internal {name!r} in this result; logged: {', '.join(self.internals) or 'none'}"
            )
        return self.internals[name]


def _jsonable(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        return x.item()
    return str(x)
