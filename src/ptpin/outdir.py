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
- :func:`claim`: the claim every writer takes, the CLI's commands and the Python API's
  writers alike (:func:`ptpin.comparison.write`, :func:`ptpin.evaluation.write` and
  :func:`~ptpin.evaluation.evaluate` with a journal, :func:`ptpin.sweep.write_csv` and
  :meth:`ptpin.sweep.Journal.append`): an :class:`OutputLock`, taken once per process
  and place. A writer of this process on a place it already claimed re-enters that
  claim (no second lock, so no refusal of itself: ``ptpin compare --out X`` claims X,
  then writes X through the API); the lock is released when the outermost claim ends.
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
import threading
import time
from pathlib import Path
from typing import Any

from .errors import OutputLockedError

__all__ = [
    "LOCK_NAME",
    "MARKER_NAME",
    "Claim",
    "OutputLock",
    "claim",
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
    _CLAIMS.clear()  # the child holds no claim of its parent's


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


#: The places this process has claimed through :func:`claim`, by the lock file's real
#: path: [the lock, how many claims hold it].
_CLAIMS: dict[str, list[Any]] = {}
_CLAIMS_LOCK = threading.Lock()


class Claim:
    """This process's claim on an output place (:func:`claim`); :meth:`release` (or the
    end of a ``with`` block) gives it up, the lock with the last claim on the place.

    Attributes:
        lock: The :class:`OutputLock` behind it (shared by the claims re-entering it).
        note: A line saying a stale lock was taken over (by the first claim), or "".
    """

    def __init__(self, lock: OutputLock, key: str, *, first: bool) -> None:
        self.lock, self._key = lock, key
        self.note = lock.note if first else ""
        self._held = True

    @property
    def held(self) -> bool:
        """Whether this claim is still held."""
        return self._held

    def release(self) -> None:
        """Give this claim up (the lock too if it was the last one); nothing if done."""
        with _CLAIMS_LOCK:
            if not self._held:
                return
            self._held = False
            entry = _CLAIMS.get(self._key)
            if entry is None or entry[0] is not self.lock:
                return
            entry[1] -= 1
            if entry[1] > 0:
                return
            del _CLAIMS[self._key]
        self.lock.release()

    def __enter__(self) -> Claim:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def claim(target: str | os.PathLike[str], *, folder: bool = True, command: str) -> Claim:
    """Claim an output folder (``folder``) or file for this process, or refuse.

    Re-entrant in one process: a place this process already claimed (another writer of
    the same run) is claimed again without a second lock.

    Args:
        target: The output folder (which must exist) or file.
        folder: Whether ``target`` is a folder (lock :data:`LOCK_NAME` inside it) or a
            file (``<file>.lock`` beside it).
        command: What claims it, named to a run that is refused (``"ptpin compare --out
            X"``, ``"ptpin.comparison.write('X')"``).

    Raises:
        OutputLockedError: Another live process holds the place (the holder named: pid,
            host, command, start), or one on another host.
        ConfigurationError: The lock file cannot be created (a folder that does not exist
            or is not writable).
    """
    from .errors import ConfigurationError, PtpinError

    path = lock_path(target, folder=folder)
    key = os.path.realpath(path)
    with _CLAIMS_LOCK:
        entry = _CLAIMS.get(key)
        if entry is not None:
            entry[1] += 1
            return Claim(entry[0], key, first=False)
        lock = OutputLock(path, command)
        try:
            lock.acquire()
        except OSError as exc:
            if isinstance(exc, PtpinError):
                raise
            raise ConfigurationError(
                f"output {str(target)!r} is not writable (its lock file {str(path)!r} "
                f"cannot be created: {exc.strerror or exc})"
            ) from None
        _CLAIMS[key] = [lock, 1]
        return Claim(lock, key, first=True)


def mark_incomplete(path: str | os.PathLike[str], text: str) -> Path:
    """Write the mark of an unfinished run (``path``: :func:`marker_path`) saying ``text``."""
    path = Path(path)
    path.write_text(text.rstrip("\n") + "\n")
    return path


def unmark(path: str | os.PathLike[str]) -> None:
    """Remove the mark of an unfinished run: its outputs are complete."""
    Path(path).unlink(missing_ok=True)
