"""Layouts of the plant blocks the compiled kernel reads (:mod:`ptpin._fast.schema`)."""

from __future__ import annotations

from .schema import Layout

__all__ = ["LAYOUTS"]

#: Every plant layout; the kernel's generated header has a view for each.
LAYOUTS: tuple[Layout, ...] = ()
