"""The output place of a run: claimed by one run at a time, marked incomplete until done.

Every command that writes (``ptpin track``, ``compare``, ``sweep``, ``paper``,
``simulate``) claims its output place before it starts:

- :class:`OutputLock`: a lock file (``.ptpin.lock`` in an output folder, ``<csv>.lock``
  beside a sweep's CSV), created with ``O_CREAT`` and held with ``fcntl.flock`` for the
  run's life (not by the processes it forks: a pool's workers close their copies); it
  names its holder (pid, host, command, start time). A second run on the
  same place is refused with :class:`~ptpin.errors.OutputLockedError` naming the
  holder. The lock dies with its process (a SIGKILL included): a lock file whose
  holder is gone is taken over with a note (its pid dead on this host, or no process
  holding the lock); one written on another host is refused (whether its holder lives
  cannot be told from here: remove the file if it is gone).
- :func:`mark_incomplete` / :func:`unmark`: a text file (``INCOMPLETE`` in a folder,
  ``<csv>.incomplete`` beside a CSV) written when the run starts and removed when its
  outputs are complete, saying what is missing and how to finish the run. An
  interrupted or killed run leaves it in place.
"""

from __future__ import annotations

import errno as _errno
import json
import os
import socket
import time
from pathlib import Path
from typing import Any

from .errors import OutputLockedError

__all__ = [
    "LOCK_NAME",
    "MARKER_NAME",
    "OutputLock",
    "lock_path",
    "mark_incomplete",
    "marker_path",
    "unmark",
]

#: The lock file inside an output folder.
LOCK_NAME = ".ptpin.lock"
#: The mark of an unfinished run inside an output folder.
MARKER_NAME = "INCOMPLETE"


def lock_path(target: str | os.PathLike[str], *, folder: bool = True) -> Path:
    """The lock file of an output folder (``folder``) or of an output file."""
    target = Path(target)
    return target / LOCK_NAME if folder else target.with_name(target.name + ".lock")


def marker_path(target: str | os.PathLike[str], *, folder: bool = True) -> Path:
    """The mark of an unfinished run in an output folder (``folder``) or beside a file."""
    target = Path(target)
    return target / MARKER_NAME if folder else target.with_name(target.name + ".incomplete")


#: The lock files this process holds, by file descriptor: a forked child (a process
#: pool's worker) closes its copies, so that the lock lives and dies with its holder.
_HELD: set[int] = set()


def _close_held_in_child() -> None:  # pragma: no cover - runs in forked children
    for fd in list(_HELD):
        try:
            os.close(fd)
        except OSError:
            pass
    _HELD.clear()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_close_held_in_child)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


def _describe(holder: dict[str, Any]) -> str:
    return (
        f"pid {holder.get('pid', '?')} on {holder.get('host', '?')}, "
        f"`{holder.get('command', '?')}`, started {holder.get('started', '?')}"
    )


class OutputLock:
    """A claim on an output place, held until :meth:`release` (or the process ends).

    Args:
        path: The lock file (:func:`lock_path`).
        command: What holds it, for the message another run gets (e.g. ``"ptpin compare
            --out X"``).

    Attributes:
        note: After :meth:`acquire`, a line saying a stale lock was taken over, or "".
    """

    def __init__(self, path: str | os.PathLike[str], command: str) -> None:
        self.path = Path(path)
        self.command = command
        self.note = ""
        self._fd: int | None = None

    def holder(self) -> dict[str, Any] | None:
        """What the lock file says of its holder, or None (no file, or unreadable)."""
        try:
            data = json.loads(self.path.read_bytes().decode("utf-8"))
        except (OSError, ValueError):
            return None
        return data if isinstance(data, dict) else None

    def acquire(self) -> OutputLock:
        """Claim the place.

        Raises:
            OutputLockedError: Another live run holds it (or a lock file from another
                host whose holder cannot be checked), naming the holder.
        """
        import fcntl

        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                os.close(fd)
                if exc.errno not in (_errno.EWOULDBLOCK, _errno.EAGAIN, _errno.EACCES):
                    raise
                raise self._refusal(self.holder(), alive=True) from None
            try:  # the holder before us may have removed the file it held: take the one there
                same = os.stat(self.path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        try:
            self.note = self._take_over(self.holder(), fd)
        except BaseException:
            os.close(fd)
            raise
        self._fd = fd
        _HELD.add(fd)
        return self

    def _take_over(self, old: dict[str, Any] | None, fd: int) -> str:
        """Write our holder over a stale one (or none); the note, or ""."""
        host = socket.gethostname()
        note = ""
        if old:
            if old.get("host") != host:
                raise self._refusal(old, alive=False)
            pid = old.get("pid")
            gone = "is gone" if not (isinstance(pid, int) and _alive(pid)) else "no longer holds it"
            note = (
                f"took over the stale lock {str(self.path)!r} of an earlier run "
                f"({_describe(old)}): that process {gone}"
            )
        me = {
            "pid": os.getpid(),
            "host": host,
            "command": self.command,
            "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        }
        os.ftruncate(fd, 0)
        os.pwrite(fd, (json.dumps(me) + "\n").encode(), 0)
        return note

    def _refusal(self, holder: dict[str, Any] | None, *, alive: bool) -> OutputLockedError:
        place = str(self.path.parent if self.path.name == LOCK_NAME else self.path)
        if alive:
            who = _describe(holder) if holder else "a process that has not yet named itself"
            return OutputLockedError(
                f"{place!r} is in use by another run ({who}); wait for it to finish, "
                "or choose another --out",
                holder=holder,
            )
        return OutputLockedError(
            f"{place!r} is claimed by a run on another host ({_describe(holder or {})}), "
            f"which cannot be checked from here; if that run is gone, remove "
            f"{str(self.path)!r}, or choose another --out",
            holder=holder,
        )

    def release(self) -> None:
        """Give the place up (the lock file removed); nothing if not held."""
        if self._fd is None:
            return
        try:
            if os.stat(self.path).st_ino == os.fstat(self._fd).st_ino:
                self.path.unlink()
        except OSError:
            pass
        _HELD.discard(self._fd)
        os.close(self._fd)
        self._fd = None

    @property
    def held(self) -> bool:
        """Whether this object holds the lock."""
        return self._fd is not None

    def __enter__(self) -> OutputLock:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()


def mark_incomplete(path: str | os.PathLike[str], text: str) -> Path:
    """Write the mark of an unfinished run (``path``: :func:`marker_path`) saying ``text``."""
    path = Path(path)
    path.write_text(text.rstrip("\n") + "\n")
    return path


def unmark(path: str | os.PathLike[str]) -> None:
    """Remove the mark of an unfinished run: its outputs are complete."""
    Path(path).unlink(missing_ok=True)
