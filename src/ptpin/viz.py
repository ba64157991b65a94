"""meshcat visualisation (the ``viz`` extra): live view, replay, HTML export.

- :class:`Viewer` shows a robot and, as a second translucent robot, its
  reference; :meth:`Viewer.show` poses both, :meth:`Viewer.replay` plays a
  :class:`~ptpin.result.SimulationResult` at real time (or faster), and
  :meth:`Viewer.live` returns a callback for :meth:`ptpin.Simulator.run`
  (``on_sample=``) that draws while the simulation runs, throttled to real
  time.
- :func:`export_html` writes a self-contained HTML animation of a result
  (meshcat's static export, with its JavaScript inlined): it opens in a
  browser with no server and no network.

The meshcat server is started on 127.0.0.1 only. Without the ``meshcat``
package every entry point raises ``ImportError`` naming the extra to install.
"""

from __future__ import annotations

import atexit
import contextlib
import io
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from .result import SimulationResult
from .robot import Robot

__all__ = ["Viewer", "export_html", "replay"]

_INSTALL = "meshcat visualisation needs the 'viz' extra: pip install 'ptpin[viz]'"


def _meshcat() -> Any:
    try:
        import meshcat
        import meshcat.animation
    except ImportError as exc:
        raise ImportError(_INSTALL) from exc
    return meshcat


class _LoopbackServer:
    """A meshcat server subprocess on 127.0.0.1 (see :mod:`ptpin._meshcat_server`)."""

    def __init__(self) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "ptpin._meshcat_server"],
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
        )
        assert self.proc.stdout is not None
        lines = [self.proc.stdout.readline().strip() for _ in range(2)]
        urls = dict(line.split("=", 1) for line in lines if "=" in line)
        if "zmq_url" not in urls:
            self.close()
            raise RuntimeError(f"the meshcat server did not start (it printed {lines!r})")
        self.zmq_url, self.web_url = urls["zmq_url"], urls["web_url"]
        atexit.register(self.close)

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:  # pragma: no cover
                self.proc.kill()


class Viewer:
    """A robot and its reference in meshcat.

    Args:
        robot: The robot (its visual meshes load here).
        reference: Also show the reference as a translucent robot.
        reference_color: RGBA of the reference robot.
        zmq_url: An existing meshcat server; default a new one on 127.0.0.1.
    """

    def __init__(
        self,
        robot: Robot,
        *,
        reference: bool = True,
        reference_color: tuple[float, float, float, float] = (0.2, 0.6, 1.0, 0.35),
        zmq_url: str | None = None,
    ) -> None:
        meshcat = _meshcat()
        import pinocchio as pin
        from pinocchio.visualize import MeshcatVisualizer

        self.robot = robot
        self._server = None if zmq_url else _LoopbackServer()
        with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints its URL; self.url has it
            self.viewer = meshcat.Visualizer(zmq_url=zmq_url or self._server.zmq_url)  # type: ignore[union-attr]
        visual = robot.visual_model
        # visual geometry only: collision meshes would double the scene (and the HTML)
        self.actual = MeshcatVisualizer(robot.model, pin.GeometryModel(), visual, copy_models=True)
        self.actual.initViewer(viewer=self.viewer)
        self.actual.loadViewerModel(rootNodeName="robot")
        self.ref = None
        if reference:
            self.ref = MeshcatVisualizer(robot.model, pin.GeometryModel(), visual, copy_models=True)
            self.ref.initViewer(viewer=self.viewer)
            self.ref.loadViewerModel(rootNodeName="reference", visual_color=list(reference_color))

    @property
    def url(self) -> str:
        """The page to open in a browser (on this machine)."""
        return self.viewer.url()

    def show(self, q: np.ndarray, q_ref: np.ndarray | None = None) -> None:
        """Pose the robot at configuration q [nq] and the reference at joint positions q_ref [nv]."""
        self.actual.display(q)
        if self.ref is not None and q_ref is not None:
            self.ref.display(self.robot.configuration(q_ref))

    def replay(self, result: SimulationResult, *, speed: float = 1.0, fps: float = 30.0) -> None:
        """Play a result at ``speed`` x real time, ``fps`` frames per second."""
        for i in _frame_indices(result, fps / speed):
            t0 = time.perf_counter()
            self.show(result.q[i], result.q_ref[i] if self.robot.one_dof else None)
            time.sleep(max(0.0, 1.0 / fps - (time.perf_counter() - t0)))

    def live(
        self, *, speed: float = 1.0, fps: float = 30.0
    ) -> Callable[[float, np.ndarray, np.ndarray], None]:
        """A callback ``(t, q, q_ref)`` that draws at most ``fps`` frames per
        second and waits so that simulated time runs at ``speed`` x real time."""
        start = time.perf_counter()
        last = [-np.inf]

        def draw(t: float, q: np.ndarray, q_ref: np.ndarray) -> None:
            if t - last[0] < speed / fps:
                return
            last[0] = t
            self.show(q, q_ref)
            ahead = t / speed - (time.perf_counter() - start)
            if ahead > 0:
                time.sleep(ahead)

        return draw

    def animation(self, result: SimulationResult, *, fps: float = 30.0) -> Any:
        """A meshcat Animation of the result (both robots), at ``fps`` frames per simulated second."""
        meshcat = _meshcat()

        anim = meshcat.animation.Animation(default_framerate=fps)
        for frame, i in enumerate(_frame_indices(result, fps)):
            with anim.at_frame(self.viewer, frame) as f:
                poses = [(self.actual, result.q[i])]
                if self.ref is not None:
                    poses.append((self.ref, self.robot.configuration(result.q_ref[i])))
                for viz, q in poses:
                    # pinocchio's own display(), writing into the animation frame
                    saved, viz.viewer = viz.viewer, f
                    try:
                        viz.display(q)
                    finally:
                        viz.viewer = saved
        return anim

    def html(self, result: SimulationResult | None = None, *, fps: float = 30.0) -> str:
        """Self-contained HTML of the scene (with the result's animation if given)."""
        if result is not None and len(result):
            # the static scene shows the first sample (what a browser draws before playing)
            self.show(result.q[0], result.q_ref[0] if self.robot.one_dof else None)
            self.viewer.set_animation(self.animation(result, fps=fps), play=True, repetitions=0)
        return self.viewer.static_html()

    def close(self) -> None:
        """Stop the meshcat server this viewer started."""
        if self._server is not None:
            self._server.close()


def _frame_indices(result: SimulationResult, fps: float) -> list[int]:
    if len(result) == 0:
        return []
    times = np.arange(result.t[0], result.t[-1] + 1e-12, 1.0 / fps)
    return sorted(set(np.searchsorted(result.t, times).clip(0, len(result) - 1).tolist()))


def export_html(
    robot: Robot, result: SimulationResult, path: str | Path, *, fps: float = 30.0
) -> Path:
    """Write a self-contained HTML animation of ``result`` to ``path``."""
    viewer = Viewer(robot)
    try:
        html = viewer.html(result, fps=fps)
    finally:
        viewer.close()
    path = Path(path)
    path.write_text(html)
    return path


def replay(robot: Robot, result: SimulationResult, *, speed: float = 1.0) -> Viewer:
    """Open a viewer, print its URL, and play ``result``; returns the viewer (still serving)."""
    viewer = Viewer(robot)
    print(f"meshcat: open {viewer.url}", file=sys.stderr)
    viewer.replay(result, speed=speed)
    return viewer
