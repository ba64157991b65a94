"""Layouts of the controller blocks the compiled kernel reads (:mod:`ptpin._fast.schema`)."""

from __future__ import annotations

from .schema import Layout

__all__ = ["LAYOUTS"]

#: Every controller layout; the kernel's generated header has a view for each.
LAYOUTS: tuple[Layout, ...] = ()
