"""meshcat visualisation (the ``viz`` extra): live view, replay, HTML export.

- :class:`Viewer` shows a robot and, as a second translucent robot, its
  reference; :meth:`Viewer.show` poses both, :meth:`Viewer.replay` plays a
  :class:`~ptpin.result.SimulationResult` at real time (or faster), and
  :meth:`Viewer.live` returns a callback for :meth:`ptpin.Simulator.run`
  (``on_sample=``) that draws while the simulation runs, throttled to real
  time.
- :func:`export_html` writes a self-contained HTML animation of a result
  (meshcat's static export, with its JavaScript inlined): it opens in a
  browser with no server and no network. It is kept light: the animation is
  sampled at ``fps`` = 30 frames per simulated second, the robots are drawn
  with their collision geometry (usually coarse meshes or primitives; pass
  ``geometry="visual"`` for the full visual meshes), and every scene command
  is gzip-compressed and inflated by the browser (``DecompressionStream``;
  sizes in docs/benchmarks.md).
- Without meshes (a URDF whose mesh files are missing), every entry point
  draws simple shapes instead — a capsule along each link, from each joint
  to the next joint or frame, and a sphere at each joint — and prints one
  line saying so. Meshes under ``package://`` roots elsewhere are found with
  ``load_robot(..., package_dirs=[...])`` (``--mesh-dir``).

The meshcat server is started on 127.0.0.1 only. Without the ``meshcat``
package every entry point raises ``ImportError`` naming the extra to install.
"""

from __future__ import annotations

import atexit
import base64
import contextlib
import gzip
import io
import re
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from .result import SimulationResult
from .robot import Robot

__all__ = [
    "GEOMETRIES",
    "Viewer",
    "compress_html",
    "export_html",
    "link_shapes",
    "replay",
    "robot_geometry",
]

_INSTALL = (
    "meshcat visualisation needs the 'viz' extra: pip install \".[viz]\" (in a ptpin checkout)"
)

#: What a viewer can draw the robot with.
GEOMETRIES = ("visual", "collision", "shapes")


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
        geometry: ``"visual"`` (meshes, default), ``"collision"`` (lighter) or
            ``"shapes"`` (capsules along the links, no files needed); missing
            meshes fall back to shapes with a one-line message on stderr.
    """

    def __init__(
        self,
        robot: Robot,
        *,
        reference: bool = True,
        reference_color: tuple[float, float, float, float] = (0.2, 0.6, 1.0, 0.35),
        zmq_url: str | None = None,
        geometry: str = "visual",
    ) -> None:
        meshcat = _meshcat()
        import pinocchio as pin
        from pinocchio.visualize import MeshcatVisualizer

        self.robot = robot
        self._server = None if zmq_url else _LoopbackServer()
        with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints its URL; self.url has it
            self.viewer = meshcat.Visualizer(zmq_url=zmq_url or self._server.zmq_url)  # type: ignore[union-attr]
        visual = robot_geometry(robot, geometry)
        # one geometry model only: a second one would double the scene (and the HTML)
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


def robot_geometry(robot: Robot, geometry: str = "visual") -> Any:
    """The ``pin.GeometryModel`` to draw ``robot`` with: its visual or collision
    geometry, or :func:`link_shapes`; missing meshes fall back to shapes (one
    line on stderr)."""
    from .errors import MeshNotFoundError, UnknownNameError

    if geometry not in GEOMETRIES:
        raise UnknownNameError("geometry", geometry, GEOMETRIES)
    if geometry == "shapes":
        return link_shapes(robot)
    try:
        return robot.visual_model if geometry == "visual" else robot.collision_model
    except MeshNotFoundError as exc:
        first = str(exc).split(";")[0]
        print(
            f"ptpin: {first}; drawing {robot.name} as capsules along its links "
            "(give the meshes' package:// root with --mesh-dir / package_dirs)",
            file=sys.stderr,
        )
        return link_shapes(robot)


def link_shapes(robot: Robot, radius: float | None = None) -> Any:
    """Simple shapes for a robot without meshes: a capsule from each joint to
    each child joint and child frame, and a sphere at each joint [m].

    Args:
        robot: The robot.
        radius: Capsule radius [m]; default 6 % of the median link length,
            within [5 mm, 40 mm].
    """
    import pinocchio as pin

    model = robot.model
    segments = _capsule_segments(model)
    lengths = [float(np.linalg.norm(b - a)) for _, a, b in segments]
    r = radius or float(np.clip(0.06 * np.median(lengths) if lengths else 0.02, 0.005, 0.04))
    geom = pin.GeometryModel()
    for i, (joint, a, b) in enumerate(segments):
        geom.addGeometryObject(_shape(f"link_{i}", model, joint, a, b, r))
    for jid in range(1, model.njoints):
        p = np.zeros(3)
        geom.addGeometryObject(_shape(f"joint_{model.names[jid]}", model, jid, p, p, 1.3 * r))
    return geom


def _capsule_segments(model: Any) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """(joint, start, end) in the joint's frame [m]: from each joint to its child
    joints and to the frames attached to it (a link's tip, a flange)."""
    segments = []
    for jid in range(1, model.njoints):
        ends = [
            model.jointPlacements[c].translation
            for c in range(1, model.njoints)
            if model.parents[c] == jid
        ]
        ends += [f.placement.translation for f in model.frames if f.parentJoint == jid]
        if not ends:  # a bare link: towards its centre of mass and as far again
            ends = [2.0 * model.inertias[jid].lever]
        seen: list[np.ndarray] = []
        for end in ends:
            end = np.array(end, dtype=float)
            if np.linalg.norm(end) > 1e-4 and not any(np.allclose(end, e) for e in seen):
                seen.append(end)
                segments.append((jid, np.zeros(3), end))
    return segments


def _shape(name: str, model: Any, joint: int, a: np.ndarray, b: np.ndarray, r: float) -> Any:
    """A capsule from a to b (a sphere when a == b) fixed to ``joint`` [m]."""
    import coal
    import pinocchio as pin

    axis = b - a
    length = float(np.linalg.norm(axis))
    if length < 1e-9:
        return pin.GeometryObject(name, joint, pin.SE3(np.eye(3), a), coal.Sphere(r))
    z = axis / length
    x = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    rot = np.column_stack([x, np.cross(z, x), z])
    return pin.GeometryObject(
        name, joint, pin.SE3(rot, 0.5 * (a + b)), coal.Capsule(r, 0.5 * length)
    )


def _frame_indices(result: SimulationResult, fps: float) -> list[int]:
    if len(result) == 0:
        return []
    times = np.arange(result.t[0], result.t[-1] + 1e-12, 1.0 / fps)
    return sorted(set(np.searchsorted(result.t, times).clip(0, len(result) - 1).tolist()))


def export_html(
    robot: Robot,
    result: SimulationResult,
    path: str | Path,
    *,
    fps: float = 30.0,
    geometry: str = "collision",
    compress: bool = True,
) -> Path:
    """Write a self-contained HTML animation of ``result`` to ``path``.

    Args:
        robot: The robot.
        result: The run to animate.
        path: The HTML file.
        fps: Frames per simulated second (the log is sampled at this rate).
        geometry: What to draw (see :class:`Viewer`); ``"collision"`` keeps it light.
        compress: gzip every scene command (the browser inflates it).
    """
    viewer = Viewer(robot, geometry=geometry)
    try:
        html = viewer.html(result, fps=fps)
    finally:
        viewer.close()
    from .result import atomic_write

    path = Path(path)
    with atomic_write(path) as tmp:
        tmp.write_text(compress_html(html) if compress else html)
    return path


_FETCH = re.compile(
    r'fetch\("data:application/octet-binary;base64,([A-Za-z0-9+/=]+)"\)\s*'
    r"\.then\(res => res\.arrayBuffer\(\)\)\s*"
    r"\.then\(buffer => viewer\.handle_command_bytearray\(new Uint8Array\(buffer\)\)\);"
)

_INFLATE = """const ptpinScene = [{blobs}];
Promise.all(ptpinScene.map(url => {{
  const packed = Uint8Array.from(atob(url.slice(url.indexOf(",") + 1)), c => c.charCodeAt(0));
  const inflated = new Blob([packed]).stream().pipeThrough(new DecompressionStream("gzip"));
  return new Response(inflated).arrayBuffer();
}})).then(scene => {{
  for (const command of scene) viewer.handle_command_bytearray(new Uint8Array(command));
}});"""


def compress_html(html: str) -> str:
    """meshcat's static HTML with each scene command gzip-compressed; the
    browser inflates them all (``DecompressionStream``, no ``fetch``) and then
    hands them to the viewer in their order."""
    blobs: list[str] = []

    def take(match: re.Match[str]) -> str:
        packed = gzip.compress(base64.b64decode(match.group(1)), 9, mtime=0)
        blobs.append(f'"data:application/gzip;base64,{base64.b64encode(packed).decode()}"')
        return "" if len(blobs) > 1 else "@@PTPIN_SCENE@@"

    out = _FETCH.sub(take, html)
    if not blobs:
        return html
    return out.replace("@@PTPIN_SCENE@@", _INFLATE.format(blobs=",\n".join(blobs)))


def replay(robot: Robot, result: SimulationResult, *, speed: float = 1.0) -> Viewer:
    """Open a viewer, print its URL, and play ``result``; returns the viewer (still serving)."""
    viewer = Viewer(robot)
    print(f"meshcat: open {viewer.url}", file=sys.stderr)
    viewer.replay(result, speed=speed)
    return viewer
