"""meshcat: loopback server, every link in the scene, the HTML animation, and a real browser."""

from __future__ import annotations

import base64
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import ptpin

pytest.importorskip("meshcat")
from ptpin.viz import Viewer, export_html


def _commands(html: str) -> list[dict]:
    """The scene commands of a static HTML page (gunzipped where compressed)."""
    import gzip

    import umsgpack

    out = []
    for b in re.findall(r'base64,([A-Za-z0-9+/=]+)"', html):
        raw = base64.b64decode(b)
        out.append(umsgpack.unpackb(gzip.decompress(raw) if raw[:2] == b"\x1f\x8b" else raw))
    return out


@pytest.fixture(scope="module")
def panda_run():
    robot = ptpin.load_robot("panda")
    return robot, ptpin.run_tracking(robot, duration=1.0).result


def _listening_addresses(port: int) -> set[str]:
    out = set()
    for line in Path("/proc/net/tcp").read_text().splitlines()[1:]:
        local, state = line.split()[1], line.split()[3]
        addr, p = local.split(":")
        if int(p, 16) == port and state == "0A":  # LISTEN
            out.add(".".join(str(int(addr[i : i + 2], 16)) for i in (6, 4, 2, 0)))
    return out


@pytest.mark.skipif(not Path("/proc/net/tcp").exists(), reason="needs Linux /proc")
def test_server_listens_on_loopback_only(panda_run):
    robot, _ = panda_run
    viewer = Viewer(robot, reference=False)
    try:
        port = int(re.search(r":(\d+)/", viewer._server.web_url).group(1))
        zmq_port = int(viewer._server.zmq_url.rsplit(":", 1)[1])
        assert _listening_addresses(port) == {"127.0.0.1"}
        assert _listening_addresses(zmq_port) == {"127.0.0.1"}
        assert viewer.url.startswith("http://127.0.0.1:")
    finally:
        viewer.close()


def test_scene_receives_every_link_of_panda_and_its_reference(panda_run):
    robot, result = panda_run
    viewer = Viewer(robot)
    try:
        viewer.show(result.q[-1], result.q_ref[-1])
        cmds = _commands(viewer.viewer.static_html())
    finally:
        viewer.close()
    objects = {c["path"] for c in cmds if c["type"] == "set_object"}
    for root in ("robot", "reference"):
        for g in robot.visual_model.geometryObjects:
            assert f"/meshcat/{root}/visuals/{g.name}" in objects
    links = {robot.model.frames[g.parentFrame].name for g in robot.visual_model.geometryObjects}
    assert {f"panda_link{i}" for i in range(8)} <= links


def test_html_export_holds_the_animation(panda_run, tmp_path):
    robot, result = panda_run
    path = export_html(robot, result, tmp_path / "run.html", fps=20)
    html = path.read_text()
    assert "<script" in html and "http://" not in html.replace(
        "http://www.w3.org", ""
    )  # no network
    anims = [c for c in _commands(html) if c["type"] == "set_animation"]
    assert len(anims) == 1
    clips = anims[0]["animations"]
    tracks = {a["path"] for a in clips}
    assert any("/robot/visuals/" in p for p in tracks) and any(
        "/reference/visuals/" in p for p in tracks
    )
    frames = max(len(a["clip"]["tracks"][0]["keys"]) for a in clips)
    assert frames == pytest.approx(20 * result.t[-1], abs=2)


CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


def _screenshot(html: Path, png: Path, profile: Path) -> np.ndarray:
    import matplotlib.image as mpimg

    subprocess.run(
        [
            CHROMIUM,
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--use-gl=angle",
            "--use-angle=swiftshader",
            "--enable-unsafe-swiftshader",
            "--disable-background-networking",
            "--disable-component-update",
            "--no-first-run",
            "--disable-sync",
            f"--user-data-dir={profile}",
            "--window-size=800,600",
            "--virtual-time-budget=10000",
            f"--screenshot={png}",
            html.as_uri(),
        ],
        check=True,
        capture_output=True,
        timeout=180,
    )
    return mpimg.imread(png)[..., :3]


@pytest.mark.skipif(CHROMIUM is None, reason="needs Debian's chromium (.ci/run installs it)")
def test_chromium_shows_the_robot(panda_run, tmp_path):
    import meshcat

    from ptpin.viz import _LoopbackServer

    robot, result = panda_run
    server = _LoopbackServer()
    try:
        (tmp_path / "empty.html").write_text(
            meshcat.Visualizer(zmq_url=server.zmq_url).static_html()
        )
    finally:
        server.close()
    export_html(robot, result, tmp_path / "robot.html")
    empty = _screenshot(tmp_path / "empty.html", tmp_path / "empty.png", tmp_path / "p1")
    shown = _screenshot(tmp_path / "robot.html", tmp_path / "robot.png", tmp_path / "p2")
    changed = np.abs(shown - empty).sum(axis=2) > 0.1
    assert changed.mean() > 0.003  # the robot's pixels (a few thousand of 480 000)
    rows, cols = np.nonzero(changed)
    assert 150 < rows.mean() < 450 and 250 < cols.mean() < 550  # in the middle of the view


def test_live_view_runs_at_real_time():
    import time

    robot = ptpin.load_robot("planar_2dof")
    viewer = Viewer(robot)
    try:
        drawn = []
        live = viewer.live(speed=1.0, fps=20)

        def on_sample(t, q, q_ref):
            live(t, q, q_ref)
            drawn.append(t)

        t0 = time.perf_counter()
        ptpin.Simulator(robot).run(None, None, 0.5, on_sample=on_sample)
        wall = time.perf_counter() - t0
    finally:
        viewer.close()
    assert len(drawn) == 500  # called at every control instant
    assert wall >= 0.45  # throttled to real time


def test_missing_meshcat_names_the_extra(monkeypatch):
    import ptpin.viz as viz

    monkeypatch.setitem(sys.modules, "meshcat", None)
    with pytest.raises(ImportError, match=r'pip install "\.\[viz\]"'):
        viz._meshcat()


def test_html_export_is_compressed_decimated_and_light(tmp_path):
    from ptpin.cli import main

    out = tmp_path / "run"
    html = tmp_path / "run.html"
    assert (
        main(["track", "--robot", "panda", "--out", str(out), "--html", str(html), "--quiet"]) == 0
    )
    written = sum(f.stat().st_size for f in out.iterdir())
    assert written < 2e6  # a 5 s Panda track: metrics, result.npz at 200 Hz, plots
    assert html.stat().st_size < 5e6
    res = ptpin.SimulationResult.load(out / "result.npz")
    assert len(res) == 1000 and res.meta["decimated_every"] == 5  # 200 Hz of a 1 kHz run
    text = html.read_text()
    assert "DecompressionStream" in text and "data:application/gzip;base64," in text
    anims = [c for c in _commands(text) if c["type"] == "set_animation"]
    frames = max(len(a["clip"]["tracks"][0]["keys"]) for a in anims[0]["animations"])
    assert frames == pytest.approx(30 * 5.0, abs=2)  # 30 frames per simulated second


def _meshless_urdf(folder: Path) -> Path:
    """A two-link arm whose links are meshes under package://arm_pkg/ (not shipped)."""
    mesh = (
        '<visual><geometry><mesh filename="package://arm_pkg/meshes/link.stl"/></geometry></visual>'
    )
    urdf = folder / "arm.urdf"
    urdf.write_text(
        f"""<?xml version="1.0"?>
<robot name="arm">
  <link name="base"/>
  <link name="l1"><inertial><origin xyz="0.2 0 0"/><mass value="1"/>
    <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>{mesh}</link>
  <link name="l2"><inertial><origin xyz="0.2 0 0"/><mass value="1"/>
    <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>{mesh}</link>
  <link name="tip"/>
  <joint name="a" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>
    <limit lower="-2" upper="2" effort="20" velocity="3"/></joint>
  <joint name="b" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0.4 0 0"/>
    <axis xyz="0 0 1"/><limit lower="-2" upper="2" effort="20" velocity="3"/></joint>
  <joint name="t" type="fixed"><parent link="l2"/><child link="tip"/><origin xyz="0.4 0 0"/></joint>
</robot>
"""
    )
    return urdf


def test_missing_meshes_draw_capsules_with_one_line_and_the_run_is_kept(tmp_path, capsys):
    from ptpin.cli import main

    urdf = _meshless_urdf(tmp_path)
    out, html = tmp_path / "run", tmp_path / "arm.html"
    args = ["track", "--robot", str(urdf), "--duration", "1.5", "--quiet"]
    assert main([*args, "--out", str(out), "--html", str(html)]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert (
        len(err) == 1 and "not found" in err[0] and "capsules" in err[0] and "--mesh-dir" in err[0]
    )
    objects = {c["path"] for c in _commands(html.read_text()) if c["type"] == "set_object"}
    links = {p.rsplit("/", 1)[1] for p in objects if "/robot/" in p}
    # a capsule from each joint to the next joint or frame, a sphere at each joint
    assert links == {"link_0", "link_1", "joint_a", "joint_b"}
    assert (out / "metrics.json").is_file()


def test_mesh_dir_finds_package_roots(tmp_path, capsys):
    from ptpin.cli import main
    from ptpin.viz import robot_geometry

    (tmp_path / "urdf_only").mkdir()
    urdf = _meshless_urdf(tmp_path / "urdf_only")
    root = tmp_path / "elsewhere"
    (root / "arm_pkg" / "meshes").mkdir(parents=True)
    (root / "arm_pkg" / "meshes" / "link.stl").write_bytes(_cube_stl())
    robot = ptpin.load_robot(urdf, package_dirs=[root])
    geom = robot_geometry(robot, "visual")
    assert {g.name.rsplit("_", 1)[0] for g in geom.geometryObjects} == {"l1", "l2"}
    assert capsys.readouterr().err == ""
    html = tmp_path / "arm.html"
    args = ["track", "--robot", str(urdf), "--duration", "1.5", "--quiet", "--mesh-dir", str(root)]
    assert main([*args, "--out", str(tmp_path / "run"), "--html", str(html)]) == 0
    assert "capsules" not in capsys.readouterr().err


def _cube_stl() -> bytes:
    """A binary STL of a 5 cm cube (12 triangles)."""
    import struct

    h = 0.025
    v = [np.array(p) * h for p in np.ndindex(2, 2, 2)]
    v = [2 * p - h for p in v]
    faces = [(0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5), (0, 5, 1)]
    faces += [(2, 3, 7), (2, 7, 6), (0, 2, 6), (0, 6, 4), (1, 5, 7), (1, 7, 3)]
    body = b"".join(struct.pack("<12fH", 0, 0, 0, *v[a], *v[b], *v[c], 0) for a, b, c in faces)
    return b"\0" * 80 + struct.pack("<I", len(faces)) + body
