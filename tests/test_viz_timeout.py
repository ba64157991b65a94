"""Issue 24: the meshcat viewer gives up after its timeout when the server does not
answer or does not start; ``track --html`` inside the ``--out`` folder the run creates."""

from __future__ import annotations

import socket
import sys
import time
from pathlib import Path

import pytest

import ptpin

pytest.importorskip("meshcat")
from ptpin import viz
from ptpin.cli import main
from ptpin.errors import ViewerError, ViewerTimeoutError


@pytest.fixture(scope="module")
def rod():
    return ptpin.load_robot("single_link")


def _assert_gives_up(rod, url: str, timeout: float) -> None:
    start = time.monotonic()
    with pytest.raises(ViewerTimeoutError, match=rf"at {url} did not answer within {timeout:g} s"):
        viz.Viewer(rod, zmq_url=url, timeout=timeout)
    elapsed = time.monotonic() - start
    assert timeout <= elapsed < timeout + 10  # bounded: the viewer does not wait for ever


def test_a_server_that_accepts_and_never_answers_is_given_up_on(rod):
    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen(8)  # connections complete; nothing is ever sent back
        _assert_gives_up(rod, f"tcp://127.0.0.1:{server.getsockname()[1]}", 0.4)


def test_nothing_listening_is_given_up_on(rod):
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    _assert_gives_up(rod, f"tcp://127.0.0.1:{port}", 0.3)


def test_the_timeout_error_is_a_typed_timeout(rod):
    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen(1)
        with pytest.raises(ptpin.PtpinError) as info:
            viz.Viewer(rod, zmq_url=f"tcp://127.0.0.1:{server.getsockname()[1]}", timeout=0.2)
    assert isinstance(info.value, TimeoutError) and info.value.timeout == 0.2


def test_a_server_that_never_starts_is_killed_after_the_timeout(rod, monkeypatch):
    monkeypatch.setattr(viz, "_SERVER_CMD", [sys.executable, "-c", "import time; time.sleep(60)"])
    start = time.monotonic()
    with pytest.raises(ViewerTimeoutError, match=r"did not start within 0\.5 s"):
        viz.Viewer(rod, timeout=0.5)
    assert time.monotonic() - start < 10


def test_a_server_that_exits_before_starting_is_a_viewer_error(rod, monkeypatch):
    monkeypatch.setattr(viz, "_SERVER_CMD", [sys.executable, "-c", "print('no zmq here')"])
    with pytest.raises(ViewerError, match=r"exited \(0\) before it started; .*'no zmq here'"):
        viz.Viewer(rod, timeout=20)


@pytest.mark.parametrize("timeout", [0, -1, float("nan"), float("inf")])
def test_a_bad_timeout_is_refused(rod, timeout):
    with pytest.raises(ptpin.ConfigurationError, match=r"viewer timeout must be finite and > 0"):
        viz.Viewer(rod, zmq_url="tcp://127.0.0.1:1", timeout=timeout)


def test_html_inside_the_out_folder_the_run_creates_is_accepted(tmp_path, monkeypatch):
    written = []

    def export(robot, result, path, **kw):  # the export itself is tested in tests/test_viz.py
        written.append((len(result), Path(path)))
        Path(path).write_text("<html></html>")
        return Path(path)

    monkeypatch.setattr(viz, "export_html", export)
    out = tmp_path / "run"  # does not exist yet
    html = out / "anim.html"
    args = ["track", "--robot", "single_link", "--duration", "0.05", "--quiet"]
    # accepted and run; 0.05 s ends before T, so the verdict is "not evaluated" (exit 3)
    assert main([*args, "--out", str(out), "--html", str(html)]) == 3
    assert (out / "metrics.json").is_file() and html.is_file()
    assert written == [(50, html)]  # 0.05 s at dt = 1 ms, written into the new folder
    # a folder the run does not create is still refused, before the run
    other = tmp_path / "elsewhere" / "anim.html"
    assert main([*args, "--out", str(tmp_path / "run2"), "--html", str(other)]) == 2
    assert not (tmp_path / "run2").exists()
