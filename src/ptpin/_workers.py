"""What every worker process of ptpin's process pools does first (sweep, compare).

- Ctrl-C is ignored: the main process decides what an interrupt stops.
- On Linux the worker asks the kernel to kill it when the process that started
  it dies (``prctl(PR_SET_PDEATHSIG, SIGKILL)``), so that a main process killed
  with SIGKILL leaves no orphaned workers waiting for work that never comes; a
  parent already gone by then (the race before the call) ends the worker at once.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys

__all__ = ["init_worker"]

_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


def init_worker(parent: int | None = None) -> None:  # pragma: no cover - runs in the workers
    """Set up a pool worker (module doc); ``parent``: the pid that started the pool."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):
        return
    if parent is not None and os.getppid() != parent:  # the parent died before the call
        os._exit(1)
