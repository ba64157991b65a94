"""One definition of every block of numbers that crosses into the compiled kernel.

A :class:`Layout` is an ordered list of named fields, each a scalar or a
per-joint array of n values. From that one list come both sides of the
boundary: :meth:`Layout.pack` fills the flat float64 array Python hands to
the kernel (by field name, every field required, nothing else accepted), and
:meth:`Layout.header` writes the C++ view the kernel reads it through (one
accessor per field, named as the field). The generated header is part of the
kernel's source, hence of its cache key: a field added, removed or moved on
the Python side rebuilds the kernel, and the two sides cannot disagree on an
order written twice by hand.

Memory order of a block of a kernel with n joints: the scalars in field
order, then each per-joint array (n values) in field order. A batch of B
items is B such blocks one after the other (:meth:`Layout.pack_batch`).

Example (C++ side, for ``Layout("pd_gravity", (Field("kp", True), ...))``)::

    ptpin::layout::pd_gravity::View P{params, n};
    double k = P.kp(j);          // per-joint value of joint j
    const double* all = P.kp();  // the n values
    ptpin::layout::scores::Ref S{out, n};  // an output block: writable accessors
    S.max_e(j) = 0.0;

The integer codes the kernel dispatches on (the controller kinds, the codes of a
string-valued choice, the order of a law's internals) are :class:`Codes`, written
into the same header as a C++ enum (``Codes("Kind", "K_", ("pd-gravity", ...))``
gives ``enum Kind : int { K_PD_GRAVITY = 0, ..., K_COUNT = 7 };``), so that the
C++ sources name them instead of repeating their numbers.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigurationError

__all__ = ["Codes", "Field", "Layout", "render_header"]


@dataclass(frozen=True)
class Field:
    """One named field of a layout.

    Attributes:
        name: Its name, a C++ identifier (also the accessor's name).
        per_joint: Whether it holds n values (one per joint) or one.
    """

    name: str
    per_joint: bool = False

    def __post_init__(self) -> None:
        if not self.name.isidentifier() or self.name.startswith("_"):
            raise ConfigurationError(
                f"layout field name {self.name!r} must be an identifier not starting with '_'"
            )


@dataclass(frozen=True)
class Layout:
    """An ordered set of fields: one block of the kernel's parameters or state.

    Attributes:
        name: The C++ namespace of its view (``ptpin::layout::<name>``).
        fields: The fields, in order.
    """

    name: str
    fields: tuple[Field, ...]

    def __post_init__(self) -> None:
        names = [f.name for f in self.fields]
        if len(set(names)) != len(names):
            raise ConfigurationError(f"layout {self.name!r} has repeated field names: {names}")
        if not self.name.isidentifier():
            raise ConfigurationError(f"layout name {self.name!r} must be an identifier")
        ordered = [f for f in self.fields if not f.per_joint] + [
            f for f in self.fields if f.per_joint
        ]
        object.__setattr__(self, "_memory_order", tuple(ordered))  # fixed: computed once

    @classmethod
    def of(cls, name: str, scalars: Iterable[str] = (), per_joint: Iterable[str] = ()) -> Layout:
        """A layout from two lists of names (scalars first, then per-joint arrays)."""
        fields = [Field(s) for s in scalars] + [Field(p, True) for p in per_joint]
        return cls(name, tuple(fields))

    @property
    def names(self) -> tuple[str, ...]:
        """The field names, in memory order."""
        return tuple(f.name for f in self._ordered())

    def _ordered(self) -> tuple[Field, ...]:
        return self._memory_order  # type: ignore[attr-defined, no-any-return]

    def size(self, n: int) -> int:
        """Number of float64 values of one block for n joints."""
        k = sum(f.per_joint for f in self.fields)
        return len(self.fields) - k + k * n

    def offset(self, name: str, n: int) -> int:
        """Index of a field's first value in a block for n joints."""
        pos = 0
        for f in self._ordered():
            if f.name == name:
                return pos
            pos += n if f.per_joint else 1
        raise ConfigurationError(
            f"layout {self.name!r} has no field {name!r}; fields: {', '.join(self.names)}"
        )

    def pack(self, n: int, values: Mapping[str, object]) -> np.ndarray:
        """One block: every field from ``values`` (per-joint ones broadcast to n).

        Raises:
            ConfigurationError: A field is missing, an unknown name is given,
                a value is not finite-or-inf real, or has the wrong shape.
        """
        names = self.names
        missing = [f for f in names if f not in values]
        extra = [k for k in values if k not in names]
        if missing or extra:
            raise ConfigurationError(
                f"layout {self.name!r}: missing fields {missing}, unknown fields {extra}; "
                f"fields: {', '.join(self.names)}"
            )
        out = np.empty(self.size(n))
        pos = 0
        for f in self._ordered():
            raw = np.asarray(values[f.name], dtype=float)
            width = n if f.per_joint else 1
            try:
                out[pos : pos + width] = raw  # a scalar or (1,) broadcasts
            except ValueError as exc:
                shape = f"({n},) or a scalar" if f.per_joint else "a scalar"
                raise ConfigurationError(
                    f"layout {self.name!r}: field {f.name!r} must be {shape}, got shape {raw.shape}"
                ) from exc
            pos += width
        if np.isnan(out).any():
            bad = [name for name in self.names if np.isnan(self.unpack(out, n)[name]).any()]
            raise ConfigurationError(f"layout {self.name!r}: fields {bad} are NaN")
        return out

    def pack_batch(self, n: int, items: Iterable[Mapping[str, object]]) -> np.ndarray:
        """B blocks one after the other, shape (B, size(n)): :meth:`pack` of each item
        (the same checks), a field at a time when every item gives it in one shape."""
        items = list(items)
        names = set(self.names)
        if not items or any(set(v) != names for v in items):
            return np.stack([self.pack(n, v) for v in items])  # pack names what is wrong
        out = np.empty((len(items), self.size(n)))
        pos = 0
        for f in self._ordered():
            width = n if f.per_joint else 1
            try:
                col = np.asarray([v[f.name] for v in items], dtype=float)
                out[:, pos : pos + width] = col.reshape(len(items), -1)
            except ValueError:  # ragged or misshaped: item by item, with pack's message
                return np.stack([self.pack(n, v) for v in items])
            pos += width
        if np.isnan(out).any():
            return np.stack([self.pack(n, v) for v in items])  # pack names the NaN fields
        return out

    def unpack_batch(self, blocks: np.ndarray, n: int) -> dict[str, np.ndarray]:
        """The fields of B blocks (shape (B, size(n))) by name: (B,) for a scalar field,
        (B, n) for a per-joint one (what :meth:`unpack` gives row by row, stacked)."""
        blocks = np.asarray(blocks, dtype=float)
        if blocks.ndim != 2 or blocks.shape[1] != self.size(n):
            raise ConfigurationError(
                f"layout {self.name!r}: blocks must have shape (B, {self.size(n)}), got {blocks.shape}"
            )
        out: dict[str, np.ndarray] = {}
        pos = 0
        for f in self._ordered():
            width = n if f.per_joint else 1
            col = blocks[:, pos : pos + width]
            out[f.name] = col.copy() if f.per_joint else col[:, 0].copy()
            pos += width
        return out

    def unpack(self, block: np.ndarray, n: int) -> dict[str, np.ndarray | float]:
        """The fields of one block by name (the inverse of :meth:`pack`)."""
        out: dict[str, np.ndarray | float] = {}
        pos = 0
        for f in self._ordered():
            if f.per_joint:
                out[f.name] = np.array(block[pos : pos + n])
                pos += n
            else:
                out[f.name] = float(block[pos])
                pos += 1
        return out

    def header(self) -> str:
        """The C++ view of this layout (see the module docstring)."""
        lines = [
            f"namespace ptpin {{ namespace layout {{ namespace {self.name} {{",
            "struct View {",
            "  const double* p;",
            "  int n;",
        ]
        scalars = [f for f in self.fields if not f.per_joint]
        arrays = [f for f in self.fields if f.per_joint]
        for i, f in enumerate(scalars):
            lines.append(f"  double {f.name}() const {{ return p[{i}]; }}")
        base = len(scalars)
        for k, f in enumerate(arrays):
            at = f"{base} + {k} * n"
            lines.append(f"  const double* {f.name}() const {{ return p + {at}; }}")
            lines.append(f"  double {f.name}(int j) const {{ return p[{at} + j]; }}")
        lines += [
            "};",
            "struct Ref {  // the same block, writable (an output block)",
            "  double* p;",
            "  int n;",
        ]
        for i, f in enumerate(scalars):
            lines.append(f"  double& {f.name}() const {{ return p[{i}]; }}")
        for k, f in enumerate(arrays):
            at = f"{base} + {k} * n"
            lines.append(f"  double* {f.name}() const {{ return p + {at}; }}")
            lines.append(f"  double& {f.name}(int j) const {{ return p[{at} + j]; }}")
        lines += [
            "};",
            f"inline int size(int n) {{ return {len(scalars)} + {len(arrays)} * n; }}",
            "}}}",
        ]
        return "\n".join(lines)


@dataclass(frozen=True)
class Codes:
    """Named integer codes the kernel dispatches on, rendered as one C++ enum.

    Attributes:
        name: The C++ enum's name (in namespace ``ptpin``).
        prefix: The prefix of its constants (``"K_"``: ``K_PD_GRAVITY``).
        values: (name, code) pairs; a name's constant is the prefix and the name in
            upper case with ``-`` as ``_``.
        count: Whether to add ``<prefix>COUNT`` (one past the largest code).
    """

    name: str
    prefix: str
    values: tuple[tuple[str, int], ...]
    count: bool = False

    def __post_init__(self) -> None:
        consts = [self.constant(k) for k, _ in self.values]
        if not self.name.isidentifier() or not all(c.isidentifier() for c in consts):
            raise ConfigurationError(
                f"codes {self.name!r}: names must give identifiers, got {consts}"
            )
        if len(set(consts)) != len(consts) or len({v for _, v in self.values}) != len(consts):
            raise ConfigurationError(f"codes {self.name!r} repeat a name or a value: {self.values}")

    @classmethod
    def of(
        cls,
        name: str,
        prefix: str,
        values: Mapping[str, int] | Iterable[str],
        *,
        count: bool = False,
    ) -> Codes:
        """Codes from a mapping name -> code, or from a sequence (code = position)."""
        items = (
            values.items()
            if isinstance(values, Mapping)
            else ((k, i) for i, k in enumerate(values))
        )
        return cls(name, prefix, tuple((str(k), int(v)) for k, v in items), count)

    def constant(self, key: str) -> str:
        """The C++ constant of one name (``"pd-observer"`` -> ``<prefix>PD_OBSERVER``)."""
        return self.prefix + key.upper().replace("-", "_")

    def header(self) -> str:
        """The C++ enum (see the module docstring)."""
        items = [f"{self.constant(k)} = {v}" for k, v in self.values]
        if self.count:
            items.append(f"{self.prefix}COUNT = {max((v for _, v in self.values), default=-1) + 1}")
        return f"enum {self.name} : int {{ {', '.join(items)} }};"


def render_header(layouts: Iterable[Layout], codes: Iterable[Codes] = ()) -> str:
    """The generated header ``ptpin_layout.hpp``: the views of all layouts, then the
    enums of all codes (namespace ``ptpin``)."""
    body = "\n\n".join(layout.header() for layout in layouts)
    enums = "\n".join(c.header() for c in codes)
    if enums:
        body += "\n\nnamespace ptpin {\n" + enums + "\n}"
    return (
        "// Generated by ptpin._fast.schema from the Python layouts: do not edit.\n"
        "#pragma once\n\n" + body + "\n"
    )
