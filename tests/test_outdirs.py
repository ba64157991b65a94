"""Nothing lost, nothing half-written (issue 24, point 3 and the writers of point 4):
every ``--out`` claimed by one run, unfinished runs marked and resumable, damaged
journals and full disks reported naming the line or the file."""

from __future__ import annotations

import contextlib
import errno
import io
import json
import os
import signal
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

import ptpin
from ptpin.cli import main
from ptpin.errors import ConfigurationError, DamagedJournalWarning, OutputLockedError
from ptpin.outdir import LOCK_NAME, MARKER_NAME, OutputLock, lock_path
from ptpin.sweep import Journal, monte_carlo

SRC = str(Path(ptpin.__file__).parents[1])
#: A tiny comparison (test_compare_cli's robot and scenarios, fewer controllers), with
#: the peak-torque rule so that the journal holds a tuning as well as cells.
COMPARE = [
    "compare",
    "--robot",
    "planar_2dof",
    "--seeds",
    "2",
    "--scenarios",
    "nominal,disturbance",
    "--controllers",
    "ptc,computed-torque",
    "--match",
    "peak-torque",
    "--bandwidth",
    "40",
    "--duration",
    "1.0",
    "--quiet",
]
CELLS = 8  # 2 controllers x 2 scenarios x 2 seeds


def _main(*argv: str) -> tuple[int, str, str]:
    err, std = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(std):
        code = main(list(argv))
    return code, std.getvalue(), err.getvalue()


def _compare(out: Path, *extra: str) -> tuple[int, str, str]:
    return _main(*COMPARE, "--workers", "1", "--out", str(out), *extra)


@pytest.fixture(scope="module")
def full_csv(tmp_path_factory) -> bytes:
    """comparison.csv of an uninterrupted run."""
    out = tmp_path_factory.mktemp("full") / "cmp"
    code, _, err = _compare(out)
    assert code == 0, err
    assert sorted(p.name for p in out.iterdir()) == [
        "comparison.csv",
        "comparison.md",
        "comparison.png",
    ]  # no lock, no mark, no journal left behind
    return (out / "comparison.csv").read_bytes()


def _env(**extra: str) -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": SRC, **extra}


def _holder(target: Path, folder: bool = True) -> subprocess.Popen:
    """Another process holding ``target``'s lock until killed."""
    code = textwrap.dedent(
        """
        import sys, time
        from ptpin.outdir import OutputLock, lock_path
        lock = OutputLock(lock_path(sys.argv[1], folder=sys.argv[2] == "1"), "ptpin compare --out X")
        lock.acquire()
        print("held", flush=True)
        time.sleep(300)
        """
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", code, str(target), "1" if folder else "0"],
        env=_env(),
        stdout=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None and proc.stdout.readline().strip() == "held"
    return proc


def _stop(proc: subprocess.Popen) -> None:
    proc.kill()
    proc.wait(timeout=30)


# ---- the lock ------------------------------------------------------------------------
def test_a_claimed_out_refuses_every_command_naming_the_holder(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    holder = _holder(out)
    try:
        for argv in (
            [*COMPARE, "--out", str(out)],
            ["track", "--robot", "planar_2dof", "--duration", "0.2", "--out", str(out), "--quiet"],
            ["paper", "--duration", "0.2", "--out", str(out)],
            ["simulate", "--robot", "planar_2dof", "--duration", "0.1", "--out", str(out)],
            [*COMPARE, "--out", str(out), "--force"],  # --force does not break a live claim
        ):
            code, std, err = _main(*argv)
            assert code == 2, (argv, err)
            assert f"is in use by another run (pid {holder.pid} on {socket.gethostname()}" in err
            assert "`ptpin compare --out X`, started 20" in err and "wrote" not in std
            assert sorted(p.name for p in out.iterdir()) == [LOCK_NAME]  # nothing started
    finally:
        _stop(holder)


def test_a_stale_lock_is_taken_over_with_a_note_and_another_hosts_is_refused(tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    out = tmp_path / "out"
    out.mkdir()
    stale = {
        "pid": dead.pid,
        "host": socket.gethostname(),
        "command": "ptpin track",
        "started": "x",
    }
    (out / LOCK_NAME).write_text(json.dumps(stale))
    argv = ["simulate", "--robot", "planar_2dof", "--duration", "0.1", "--out", str(out)]
    code, std, err = _main(*argv, "--quiet")
    assert code == 0, err
    assert (
        f"took over the stale lock {str(out / LOCK_NAME)!r} of an earlier run (pid {dead.pid}"
        in err
    )
    assert "that process is gone" in err and "wrote result.npz" in std
    assert sorted(p.name for p in out.iterdir()) == ["result.npz"]
    other = tmp_path / "other"
    other.mkdir()
    (other / LOCK_NAME).write_text(json.dumps({**stale, "host": "elsewhere", "pid": 1}))
    code, _, err = _main("simulate", "--robot", "planar_2dof", "--out", str(other))
    assert code == 2 and "is claimed by a run on another host (pid 1 on elsewhere" in err
    assert f"remove {str(other / LOCK_NAME)!r}" in err


def test_one_lock_per_place_in_one_process_too(tmp_path):
    lock = OutputLock(lock_path(tmp_path), "first").acquire()
    with pytest.raises(OutputLockedError, match=r"in use by another run \(pid \d+ .*`first`"):
        OutputLock(lock_path(tmp_path), "second").acquire()
    lock.release()
    assert not (tmp_path / LOCK_NAME).exists()
    with OutputLock(lock_path(tmp_path), "third") as again:
        assert again.held and again.holder()["command"] == "third"  # type: ignore[index]


def test_the_api_writers_are_refused_where_another_process_writes(tmp_path):
    """ptpin.comparison.write, ptpin.evaluation.write and evaluate with a journal (the
    folder), ptpin.sweep.write_csv and a sweep Journal (the CSV) claim the lock the CLI
    claims: with another process holding it, each is refused naming the holder, before
    it writes anything."""
    from ptpin import comparison, evaluation
    from ptpin.sweep import write_csv

    out = tmp_path / "out"
    out.mkdir()
    csv = tmp_path / "sweep.csv"
    holders = [_holder(out), _holder(csv, folder=False)]
    who = r"is in use by another run \(pid {} on .*`ptpin compare --out X`, started 20"
    try:
        refused = [
            (lambda: comparison.write(None, out), holders[0]),  # refused before ev is read
            (lambda: evaluation.write(None, out), holders[0]),
            (
                lambda: Journal(out / "compare.journal", of="comparison").append(0, {}, {}),
                holders[0],
            ),
            (
                lambda: evaluation.evaluate(
                    ptpin.load_robot("planar_2dof"),
                    ("ptc",),
                    seeds=(0,),
                    journal=Journal(out / "compare.journal", of="comparison"),
                    workers=1,
                ),
                holders[0],
            ),
            (lambda: write_csv([{"a": 1}], csv), holders[1]),
            (lambda: Journal(tmp_path / "sweep.csv.journal").append(0, {}, {}), holders[1]),
        ]
        for write, holder in refused:
            with pytest.raises(OutputLockedError, match=who.format(holder.pid)) as err:
                write()
            assert err.value.holder["pid"] == holder.pid
        assert sorted(p.name for p in out.iterdir()) == [LOCK_NAME]  # nothing written
        assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "sweep.csv.lock"]
    finally:
        for holder in holders:
            _stop(holder)
    # the holders gone, the same writers run (and leave no lock behind)
    assert write_csv([{"a": 1}], csv).read_text() == "a\n1\n"
    Journal(out / "compare.journal", of="comparison").append(0, {}, {"x": 1.0})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "sweep.csv"]
    assert sorted(p.name for p in out.iterdir()) == ["compare.journal"]


def test_a_writer_re_enters_its_own_process_claim(tmp_path):
    """Under a claim of this process (ptpin compare's on its --out) the API writers claim
    the same place again without a second lock: no refusal of itself, no deadlock; the
    lock, still the outer claim's, goes with the outer claim; another process is still
    refused meanwhile."""
    from ptpin.outdir import claim
    from ptpin.sweep import write_csv

    csv = tmp_path / "sweep.csv"
    with claim(tmp_path, command="outer") as outer, claim(csv, folder=False, command="csv"):
        Journal(tmp_path / "compare.journal", of="comparison").append(0, {}, {"x": 1.0})
        with claim(tmp_path, command="inner") as inner:
            assert inner.lock is outer.lock and inner.held
        assert outer.held and (tmp_path / LOCK_NAME).exists()
        assert OutputLock(lock_path(tmp_path), "x").holder()["command"] == "outer"  # type: ignore[index]
        write_csv([{"a": 1}], csv)
        Journal(tmp_path / "sweep.csv.journal").append(0, {}, {"x": 1.0})
        assert (tmp_path / "sweep.csv.lock").exists()
        code = "from ptpin.sweep import write_csv; import sys; write_csv([{'a': 2}], sys.argv[1])"
        other = subprocess.run(
            [sys.executable, "-c", code, str(csv)], env=_env(), capture_output=True, text=True
        )
        assert other.returncode == 1 and "OutputLockedError" in other.stderr
        assert f"pid {os.getpid()} " in other.stderr and "`csv`" in other.stderr
    assert not (tmp_path / LOCK_NAME).exists() and not (tmp_path / "sweep.csv.lock").exists()
    assert csv.read_text() == "a\n1\n"


# ---- compare: journal, interrupt, kill, resume ---------------------------------------
def _interrupt_after(monkeypatch, k: int) -> None:
    """Ctrl-C after k cells (in this process: --workers 1)."""
    import ptpin.evaluation as ev

    real, calls = ev.run_cell, [0]

    def cell(*args, **kw):
        if calls[0] == k:
            raise KeyboardInterrupt
        calls[0] += 1
        return real(*args, **kw)

    monkeypatch.setattr(ev, "run_cell", cell)


def test_an_interrupted_compare_keeps_its_cells_and_resume_equals_a_full_run(
    tmp_path, monkeypatch, full_csv
):
    out = tmp_path / "cmp"
    _interrupt_after(monkeypatch, 3)
    code, _, err = _compare(out)
    assert code == 130
    assert f"interrupted; the finished cells are kept in {out / 'compare.journal'}" in err
    assert "finish with: ptpin compare --robot planar_2dof" in err and "--resume" in err
    assert sorted(p.name for p in out.iterdir()) == [MARKER_NAME, "compare.journal"]
    lines = (out / "compare.journal").read_text().splitlines()
    kinds = [json.loads(line)["kind"] for line in lines]
    assert kinds == ["tuning", "cell", "cell", "cell"]  # the matching, then 3 cells
    mark = (out / MARKER_NAME).read_text()
    assert "Missing: comparison.csv, comparison.md and comparison.png" in mark
    assert "kept in compare.journal" in mark and mark.rstrip().endswith("--resume")
    monkeypatch.undo()
    code, _, err = _compare(out)  # not silently restarted
    assert code == 2 and "holds an unfinished run" in err and "pass --resume to finish it" in err
    code, _, err = _compare(out, "--resume")
    assert code == 0, err
    assert "resuming: 4 finished tunings and cells" in err
    assert (out / "comparison.csv").read_bytes() == full_csv
    assert sorted(p.name for p in out.iterdir()) == [
        "comparison.csv",
        "comparison.md",
        "comparison.png",
    ]
    code, _, err = _compare(out, "--resume")
    assert code == 2 and "it is complete (nothing to resume)" in err


def test_compare_interrupted_before_any_cell_leaves_nothing_behind(tmp_path, monkeypatch):
    out = tmp_path / "cmp"
    _interrupt_after(monkeypatch, 0)
    code, _, err = _compare(out, "--match", "bandwidth")
    assert code == 130 and "no cell had finished, nothing was kept" in err
    assert not out.exists()  # created by the run, nothing in it worth keeping


_SLOW_COMPARE = textwrap.dedent(
    """
    import sys, time
    import ptpin.evaluation as ev
    real = ev.run_cell
    def slow(*args, **kw):
        out = real(*args, **kw)
        time.sleep(0.3)
        return out
    ev.run_cell = slow
    from ptpin.cli import main
    sys.exit(main(sys.argv[1:]))
    """
)


def _slow_compare(out: Path, *extra: str) -> subprocess.Popen:
    """A compare whose cells take 0.3 s more each, in a subprocess."""
    return subprocess.Popen(
        [sys.executable, "-c", _SLOW_COMPARE, *COMPARE, "--out", str(out), *extra],
        env=_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _wait_for_lines(path: Path, n: int, proc: subprocess.Popen) -> None:
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if path.is_file() and len(path.read_bytes().splitlines()) >= n:
            return
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.02)
    raise AssertionError(f"{path} never reached {n} lines")


def test_a_second_run_on_the_out_of_a_running_compare_is_refused_before_it_starts(tmp_path):
    out = tmp_path / "cmp"
    proc = _slow_compare(out, "--workers", "1")
    try:
        _wait_for_lines(out / "compare.journal", 1, proc)  # running, its first result in
        for argv in (
            [*COMPARE, "--workers", "1", "--out", str(out)],
            ["track", "--robot", "planar_2dof", "--duration", "0.2", "--out", str(out), "--quiet"],
        ):
            code, std, err = _main(*argv)
            assert code == 2 and f"is in use by another run (pid {proc.pid} on " in err, err
            assert "wrote" not in std
        assert proc.poll() is None  # the first run goes on, untouched
    finally:
        _stop(proc)


def test_a_killed_compare_is_marked_incomplete_and_resume_finishes_it(tmp_path, full_csv):
    out = tmp_path / "cmp"
    proc = _slow_compare(out, "--workers", "1")
    _wait_for_lines(out / "compare.journal", 3, proc)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    names = sorted(p.name for p in out.iterdir())
    assert names == [LOCK_NAME, MARKER_NAME, "compare.journal"]  # no comparison.* at all
    assert "has not finished" in (out / MARKER_NAME).read_text()
    code, _, err = _compare(out, "--resume")
    assert code == 0, err
    assert (
        f"took over the stale lock {str(out / LOCK_NAME)!r} of an earlier run (pid {proc.pid}"
        in err
    )
    assert (out / "comparison.csv").read_bytes() == full_csv
    assert not (out / MARKER_NAME).exists() and not (out / LOCK_NAME).exists()


def test_ctrl_c_on_the_process_pool_stops_the_workers_and_keeps_the_cells(tmp_path, full_csv):
    out = tmp_path / "cmp"
    proc = _slow_compare(out, "--workers", "2")
    _wait_for_lines(out / "compare.journal", 3, proc)
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert time.monotonic() - t0 < 20  # the workers are stopped, not waited for
    kept = len((out / "compare.journal").read_bytes().splitlines())
    assert 3 <= kept < CELLS + 1 and (out / MARKER_NAME).is_file()
    assert "Traceback" not in err  # the workers ignore the Ctrl-C, the main process decides
    code, _, err = _compare(out, "--resume")
    assert code == 0 and f"resuming: {kept} finished" in err
    assert (out / "comparison.csv").read_bytes() == full_csv


def test_compare_on_a_dask_cluster_equals_the_local_run(tmp_path, full_csv):
    distributed = pytest.importorskip("dask.distributed")
    with distributed.LocalCluster(
        n_workers=1,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
    ) as cluster:
        code, _, err = _main(*COMPARE, "--dask", cluster.scheduler_address, "--out", str(tmp_path))
    assert code == 0, err
    assert (tmp_path / "comparison.csv").read_bytes() == full_csv


@pytest.mark.parametrize("address", ["tcp://127.0.0.1:notaport", "tcp://127.0.0.1:1"])
def test_an_unreachable_dask_scheduler_is_refused_leaving_nothing(tmp_path, monkeypatch, address):
    pytest.importorskip("dask.distributed")
    import ptpin.cli

    monkeypatch.setattr(ptpin.cli, "DASK_TIMEOUT", 1.0)
    code, _, err = _main(*COMPARE, "--dask", address, "--out", str(tmp_path / "cmp"))
    assert code == 2 and f"cannot reach the Dask scheduler {address!r}" in err
    assert not (tmp_path / "cmp").exists()
    cfg = _sweep_config(tmp_path / "s.toml")
    code, _, err = _main("sweep", str(cfg), "--out", str(tmp_path / "s.csv"), "--dask", address)
    assert code == 2 and f"cannot reach the Dask scheduler {address!r}" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.toml"]


# ---- sweep: the lock guards --resume and --force ---------------------------------------
def _sweep_config(path: Path, extra: str = "") -> Path:
    path.write_text(
        'robot = "planar_2dof"\nduration = 0.2\nbatch_size = 1\nworkers = 1\n'
        f"[grid]\ndisturbance = [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7]\n{extra}"
    )
    return path


def _running_with(text: str) -> list[int]:
    """The pids of live processes (not zombies) whose command line holds ``text``."""
    pids = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            state = (d / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if text in cmd and state != "Z":
            pids.append(int(d.name))
    return pids


def test_a_running_sweep_refuses_resume_and_force_and_a_killed_one_resumes(tmp_path, monkeypatch):
    cfg = _sweep_config(tmp_path / "s.toml", '_fault = ["sleep:0.4"]\n')
    out, journal = tmp_path / "s.csv", tmp_path / "s.csv.journal"
    proc = subprocess.Popen(
        [sys.executable, "-m", "ptpin", "sweep", str(cfg), "--out", str(out), "--quiet"],
        env=_env(PTPIN_TEST_HOOKS="1"),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    _wait_for_lines(journal, 2, proc)
    for flag in ("--resume", "--force"):
        code, _, err = _main(
            "sweep", str(_sweep_config(tmp_path / "t.toml")), "--out", str(out), flag
        )
        assert code == 2 and f"is in use by another run (pid {proc.pid} on " in err, err
        assert "ptpin sweep" in err
    assert len(journal.read_bytes().splitlines()) >= 2  # --force deleted nothing
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    deadline = time.monotonic() + 10  # its pool workers die with it (PR_SET_PDEATHSIG)
    while _running_with(str(cfg)) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert _running_with(str(cfg)) == [], "the killed sweep's pool workers outlived it"
    mark = out.with_name("s.csv.incomplete").read_text()
    assert "Missing: the CSV" in mark and "--resume" in mark
    monkeypatch.setenv("PTPIN_TEST_HOOKS", "1")  # the same sweep, its sleeps included
    code, _, err = _main("sweep", str(cfg), "--out", str(out), "--quiet", "--resume")
    assert code == 0, err
    assert "took over the stale lock" in err and "resuming: " in err
    assert len(out.read_text().splitlines()) == 9
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.csv", "s.toml", "t.toml"]


# ---- damaged journals, bad ranges -----------------------------------------------------
def test_damaged_journal_lines_are_skipped_naming_the_line(tmp_path):
    scen = [{"payload": 0.0}, {"payload": 0.5}, {"payload": 1.0}]
    j = Journal(tmp_path / "s.journal")
    j.append(0, scen[0], {"payload": 0.0, "error": ""})
    with j.path.open("ab") as fh:
        fh.write(b'{"i": 1, "scenario": {"payload": 0.5}, "record": {"a": "\xff\xfe"}}\n')
        fh.write(b'{"i": 1, "scenario": {"payload": 0.5}, "record": 5}\n')
        fh.write(b'{"i": -1, "scenario": {"payload": 1.0}, "record": {}}\n')
        fh.write(b'{"i": "2", "scenario": {"payload": 1.0}, "record": {}}\n')
        fh.write(b'{"i": 2, "scenario": 5, "record": {}}\n')
        fh.write(b"[1, 2]\n")
    j.append(2, scen[2], {"payload": 1.0, "error": ""})
    with pytest.warns(DamagedJournalWarning) as seen:
        done = j.load(scen)
    assert sorted(done) == [0, 2]
    assert [str(w.message).split(": ")[1].split(" is")[0] for w in seen] == [
        f"line {n}" for n in range(2, 8)
    ]
    assert "skipped (its scenario runs again)" in str(seen[0].message)


def test_a_sweep_resumes_over_a_damaged_journal(tmp_path):
    cfg = _sweep_config(tmp_path / "s.toml")
    out, journal = tmp_path / "s.csv", tmp_path / "s.csv.journal"
    journal.write_bytes(
        b'\xff\xfe not json\n{"i": 3, "scenario": {"disturbance": 0.3}, "record": 5}\n'
    )
    code, _, err = _main("sweep", str(cfg), "--out", str(out), "--quiet", "--resume")
    assert code == 0, err
    # the command line prints each warning as one line (cli._one_line_warnings)
    seen = [ln for ln in err.splitlines() if ln.startswith("ptpin: warning: ")]
    assert len(seen) == 2, err
    assert "line 1 is damaged" in seen[0] and "line 2 is damaged" in seen[1]
    assert len(out.read_text().splitlines()) == 9 and not journal.exists()


@pytest.mark.parametrize(
    "low, high", [(float("nan"), 1.0), (0.0, float("inf")), (-float("inf"), 0)]
)
def test_a_monte_carlo_range_must_be_finite(low, high):
    with pytest.raises(
        ConfigurationError, match=r"range of 'payload' must be \(low, high\) of finite"
    ):
        monte_carlo(3, payload=(low, high))


def test_a_monte_carlo_range_with_nan_in_a_sweep_file_is_one_line(tmp_path):
    cfg = tmp_path / "s.toml"
    cfg.write_text('robot = "planar_2dof"\n[monte_carlo]\nn = 2\ndisturbance = [nan, 1.0]\n')
    code, _, err = _main("sweep", str(cfg), "--out", str(tmp_path / "s.csv"))
    assert code == 2
    assert (
        "range of 'disturbance' must be (low, high) of finite numbers with low <= high, got (nan, 1.0)"
        in err
    )


# ---- a full disk ----------------------------------------------------------------------
DISK_ERRORS = [errno.ENOSPC, errno.EDQUOT, errno.EROFS]


def _fail_writes(monkeypatch, code: int, suffix: str) -> None:
    """os.replace (the rename that ends every atomic write) fails for files ending in
    ``suffix``, as a full disk, a quota or a read-only file system would fail it."""
    real = os.replace

    def replace(src, dst, *a, **kw):
        if str(dst).endswith(suffix):
            raise OSError(code, os.strerror(code))
        return real(src, dst, *a, **kw)

    monkeypatch.setattr(os, "replace", replace)


@pytest.mark.parametrize("code", DISK_ERRORS)
def test_every_atomic_write_names_the_file_on_a_disk_error_and_keeps_the_old_one(
    tmp_path, monkeypatch, code
):
    from ptpin.errors import OutputWriteError
    from ptpin.result import atomic_write

    path = tmp_path / "metrics.json"
    path.write_text("old")
    _fail_writes(monkeypatch, code, "metrics.json")
    with pytest.raises(OutputWriteError) as info, atomic_write(path) as tmp:
        tmp.write_text("new")
    assert str(info.value) == (f"could not write {str(path)!r}: {os.strerror(code)} [Errno {code}]")
    assert info.value.errno == code and info.value.path == str(path)
    assert isinstance(info.value, OSError) and isinstance(info.value, ptpin.PtpinError)
    assert path.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == [
        "metrics.json"
    ]  # no temporary file left


def test_a_full_disk_in_compare_names_the_file_and_keeps_the_cells(tmp_path, monkeypatch, full_csv):
    out, code = tmp_path / "cmp", errno.ENOSPC
    _fail_writes(monkeypatch, code, "comparison.png")
    status, _, err = _compare(out)
    assert status == 2
    assert (
        f"could not write {str(out / 'comparison.png')!r}: {os.strerror(code)} [Errno {code}]"
        in err
    )
    assert f"kept: the finished work in {str(out / 'compare.journal')!r}" in err
    assert f"comparison.csv, comparison.md in {str(out)!r}" in err and "--resume" in err
    assert (out / MARKER_NAME).is_file() and not list(out.glob(".comparison.png*"))
    assert len((out / "compare.journal").read_bytes().splitlines()) == CELLS + 1
    monkeypatch.undo()
    status, _, err = _compare(out, "--resume")
    assert status == 0, err
    assert (out / "comparison.csv").read_bytes() == full_csv and (out / "comparison.png").is_file()


def test_a_full_disk_in_sweep_names_the_csv_or_the_journal(tmp_path, monkeypatch):
    cfg = _sweep_config(tmp_path / "s.toml")
    out, journal = tmp_path / "s.csv", tmp_path / "s.csv.journal"
    _fail_writes(monkeypatch, errno.ENOSPC, "s.csv")
    code, _, err = _main("sweep", str(cfg), "--out", str(out), "--quiet")
    assert code == 2 and f"could not write {str(out)!r}: No space left on device [Errno 28]" in err
    assert f"kept: the finished work in {str(journal)!r}" in err
    assert len(journal.read_bytes().splitlines()) == 8
    monkeypatch.undo()

    def fsync(fd):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "fsync", fsync)
    code, _, err = _main("sweep", str(cfg), "--out", str(tmp_path / "u.csv"), "--quiet")
    assert code == 2
    assert f"could not write {str(tmp_path / 'u.csv.journal')!r}: No space left on device" in err
    assert f"kept: the records already in {str(tmp_path / 'u.csv.journal')!r}" in err
    monkeypatch.undo()
    code, _, err = _main("sweep", str(cfg), "--out", str(out), "--quiet", "--resume")
    assert code == 0 and "resuming: 8 of 8" in err and len(out.read_text().splitlines()) == 9


def test_a_full_disk_in_track_names_the_file_and_what_was_written(tmp_path, monkeypatch):
    out = tmp_path / "t"
    _fail_writes(monkeypatch, errno.ENOSPC, "result.npz")
    code, _, err = _main(
        "track", "--robot", "planar_2dof", "--duration", "0.2", "--out", str(out), "--quiet"
    )
    assert code == 2
    assert f"could not write {str(out / 'result.npz')!r}: No space left on device [Errno 28]" in err
    assert f"kept: metrics.json in {str(out)!r}" in err
    assert "Run it again with --force" in (out / MARKER_NAME).read_text()
