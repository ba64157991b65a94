"""Simulation results: plain arrays, saved as npz or CSV. Plots and metrics
are functions of a result (:mod:`ptpin.plots`, :mod:`ptpin.metrics`)."""

from __future__ import annotations

import contextlib
import csv
import json
import os
import struct
import tempfile
import zipfile
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import (
    ConfigurationError,
    InputFileNotFoundError,
    OutputExistsError,
    OutputWriteError,
    PtpinError,
)

__all__ = ["SimulationResult", "atomic_write"]


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike[str], *, overwrite: bool = True) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it is renamed onto ``path``.

    A reader never sees a half-written file, and an interrupted write leaves
    the old file (if any) as it was and no temporary file behind.

    Raises:
        OutputExistsError: ``path`` exists and ``overwrite`` is False.
        OutputWriteError: The file could not be written (disk full, quota, read-only
            file system...), naming ``path``; the old file, if any, is left as it was.
    """
    path = Path(path)
    if not overwrite and path.exists():
        raise OutputExistsError(f"{str(path)!r} exists; refusing to overwrite it")
    try:
        fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        os.close(fd)
    except OSError as exc:
        raise OutputWriteError.of(path, exc) from exc
    tmp = Path(name)
    try:
        yield tmp
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException as exc:
        tmp.unlink(missing_ok=True)
        if isinstance(exc, OSError) and not isinstance(exc, PtpinError):
            raise OutputWriteError.of(path, exc) from exc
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


#: Joint signals written to CSV, with the kind of unit each carries.
_CSV_SIGNALS = (
    ("joint_pos", "pos"),
    ("q_ref", "pos"),
    ("error", "pos"),
    ("v", "vel"),
    ("v_ref", "vel"),
    ("ddq", "acc"),
    ("tau_cmd", "eff"),
    ("tau", "eff"),
    ("disturbance", "eff"),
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
        meta: Plain data about the run (robot, joint names, joint units, dt,
            integrator, stop parameters...).
        stop_contact: Where a joint was pressed against a hard stop, bool
            (N, nv); ``None`` when the run did not model stops.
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
    stop_contact: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def joint_names(self) -> list[str]:
        """Names of the velocity coordinates."""
        return list(self.meta.get("joint_names", [f"j{i}" for i in range(self.v.shape[1])]))

    def units(self, j: int) -> tuple[str, str, str]:
        """(position, velocity, effort) units of joint ``j``: ("rad", "rad/s", "N·m")
        or, for a prismatic joint, ("m", "m/s", "N")."""
        units = self.meta.get("joint_units")
        if units and j < len(units):
            return tuple(units[j])  # type: ignore[return-value]
        return ("rad", "rad/s", "N·m")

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
            stop_contact=None if self.stop_contact is None else self.stop_contact[:n].copy(),
        )

    def decimated(self, every: int) -> SimulationResult:
        """Every ``every``-th sample (a copy; ``meta["decimated_every"]`` records it)."""
        if not isinstance(every, int) or every < 1:
            raise ConfigurationError(f"every must be an integer >= 1, got {every!r}")
        kw = {k: getattr(self, k)[::every].copy() for k in (*_ARRAYS, "joint_pos", "error")}
        meta = dict(self.meta)
        meta["decimated_every"] = every * int(meta.get("decimated_every", 1))
        return SimulationResult(
            **kw,
            internals={k: a[::every].copy() for k, a in self.internals.items()},
            meta=meta,
            stop_contact=None if self.stop_contact is None else self.stop_contact[::every].copy(),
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
        if self.stop_contact is not None:
            arrays["stop_contact"] = self.stop_contact
        arrays["meta_json"] = np.array(json.dumps(self.meta, default=_jsonable))
        with atomic_write(path, overwrite=overwrite) as tmp, tmp.open("wb") as fh:
            np.savez_compressed(fh, **arrays)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> SimulationResult:
        """Read a result written by :meth:`save`, every member checked.

        Raises:
            InputFileNotFoundError: No file at ``path``.
            ConfigurationError: The file is not a result: not an npz archive, truncated
                or damaged (a bad checksum, a corrupt stream), a member missing, of the
                wrong type or shape (arrays of different lengths), or metadata that is not
                a JSON object. The message names the file and the member.
        """
        path = Path(path)
        where = f"result file {str(path)!r}"
        if not path.is_file():
            raise InputFileNotFoundError(f"{where} does not exist (or is not a file)")
        member = "the archive"
        try:
            f = np.load(path, allow_pickle=False)
            if not isinstance(f, np.lib.npyio.NpzFile):
                raise ValueError("it holds one array, not an npz archive of a result")
            with f:
                arrays = {}
                for member in (*_ARRAYS, "joint_pos", "error"):
                    arrays[member] = f[member]
                internals = {}
                for member in (k for k in f.files if k.startswith("internal__")):
                    internals[member[len("internal__") :]] = f[member]
                member = "stop_contact"
                contact = f[member] if member in f.files else None
                member = "meta_json"
                meta = json.loads(str(f[member]))
        except _DAMAGED as exc:
            what = f"no member {member!r}" if isinstance(exc, KeyError) else f"{member}: {exc}"
            raise ConfigurationError(
                f"{where} cannot be read as a result (damaged, truncated or not written by "
                f"SimulationResult.save?): {what}"
            ) from exc
        if not isinstance(meta, dict):
            raise ConfigurationError(f"{where}: meta_json must be a JSON object, got {meta!r:.80}")
        _check_shapes(where, arrays, internals, contact)
        return cls(**arrays, internals=internals, meta=meta, stop_contact=contact)

    def to_csv(self, path: str | os.PathLike[str], *, overwrite: bool = True) -> Path:
        """Write one row per sample, one column per scalar signal (atomically:
        an interrupted write leaves no partial file).

        Raises:
            OutputExistsError: The file exists and ``overwrite`` is False.

        Columns: ``t [s]``, then ``<signal>[<joint>] [<unit>]`` for the joint
        signals (rad, rad/s, rad/s², N·m; m, m/s, m/s², N on prismatic joints)
        and ``<internal>[<i>]`` for the controller's internals (flattened).
        """
        path = Path(path)
        names = self.joint_names
        cols: list[tuple[str, np.ndarray]] = [("t [s]", self.t)]
        for key, kind in _CSV_SIGNALS:
            arr = getattr(self, key)
            cols += [
                (f"{key}[{names[j]}] [{self._unit(j, kind)}]", arr[:, j])
                for j in range(arr.shape[1])
            ]
        cols += [
            (f"saturated[{names[j]}]", self.saturated[:, j].astype(int)) for j in range(len(names))
        ]
        if self.stop_contact is not None:
            cols += [
                (f"stop_contact[{names[j]}]", self.stop_contact[:, j].astype(int))
                for j in range(len(names))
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

    def _unit(self, j: int, kind: str) -> str:
        pos, vel, eff = self.units(j)
        return {"pos": pos, "vel": vel, "acc": f"{pos}/s²", "eff": eff}[kind]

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


#: What numpy and zipfile raise on a damaged archive (a bad header, checksum or stream;
#: a member missing; an unknown compression method in a flipped byte).
_DAMAGED = (
    ValueError,
    KeyError,
    EOFError,
    OSError,
    zipfile.BadZipFile,
    zlib.error,
    NotImplementedError,
    struct.error,
    OverflowError,
)


def _check_shapes(
    where: str,
    arrays: dict[str, np.ndarray],
    internals: dict[str, np.ndarray],
    contact: np.ndarray | None,
) -> None:
    """Refuse members of the wrong kind or shape: t (N,) and q (N, nq) numbers, the joint
    signals (N, nv) numbers, ``saturated`` and ``stop_contact`` (N, nv) booleans, every
    internal N rows (one length N for all)."""
    t, q, v = arrays["t"], arrays["q"], arrays["v"]
    n = t.shape[0] if t.ndim == 1 else -1
    nv = v.shape[1] if v.ndim == 2 else -1

    def bad(name: str, a: np.ndarray, expected: str) -> ConfigurationError:
        return ConfigurationError(
            f"{where}: member {name!r} has shape {a.shape} and dtype {a.dtype}; expected "
            f"{expected} (N = {n} samples of t, nv = {nv} joints of v)"
        )

    if n < 0 or t.dtype.kind not in "iuf":
        raise bad("t", t, "a 1-D array of times [s]")
    if nv < 0 or v.shape[0] != n or v.dtype.kind not in "iuf":
        raise bad("v", v, "numbers of shape (N, nv)")
    if q.ndim != 2 or q.shape[0] != n or q.dtype.kind not in "iuf":
        raise bad("q", q, "numbers of shape (N, nq)")
    for name, a in arrays.items():
        if name in ("t", "q"):
            continue
        kinds = "b" if name == "saturated" else "iuf"
        if a.shape != (n, nv) or a.dtype.kind not in kinds:
            kind = "booleans" if name == "saturated" else "numbers"
            raise bad(name, a, f"{kind} of shape (N, nv) = ({n}, {nv})")
    if contact is not None and (contact.shape != (n, nv) or contact.dtype.kind != "b"):
        raise bad("stop_contact", contact, f"booleans of shape (N, nv) = ({n}, {nv})")
    for name, a in internals.items():
        if a.ndim == 0 or a.shape[0] != n or a.dtype.kind not in "biuf":
            raise bad(f"internal__{name}", a, f"numbers with N = {n} rows")


def _jsonable(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        return x.item()
    return str(x)
