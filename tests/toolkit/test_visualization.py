"""Visualisation: visual geometry, standalone HTML animations checked in headless Chromium."""

from __future__ import annotations

import base64
import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import umsgpack
from PIL import Image

from toolkit.exceptions import DimensionError, ParameterError, PinmpcError
from toolkit.robot import load_urdf
from toolkit.visualization import READY_MARKER, Viewer, animate, visual_model

ORANGE = (0.90, 0.50, 0.15)  # planar_2dof's second link (urdf/planar_2dof.urdf)


def swing(robot, n=30, duration=1.0):
    """A 1 s swing away from neutral and back (not symmetric in time: the halves mirror)."""
    t = np.linspace(0.0, duration, n)
    amp = np.linspace(0.8, 0.5, robot.nv)
    q0 = robot.neutral()
    q = np.array([pin.integrate(robot.model, q0, amp * np.sin(2 * np.pi * tk / duration)) for tk in t])
    return t, q


def commands(html_path: Path) -> list[dict]:
    """The MeshCat commands embedded in an animation page, unpacked."""
    text = html_path.read_text(encoding="utf-8")
    match = re.search(r"var pinmpcCommands = (\[.*?\]);", text, re.S)
    assert match, "no embedded command list"
    return [umsgpack.unpackb(base64.b64decode(b)) for b in json.loads(match.group(1))]


# --- the HTML file ---------------------------------------------------------------------


@pytest.fixture(scope="module")
def planar_html(planar, tmp_path_factory):
    t, q = swing(planar)
    return animate(planar, t, q, tmp_path_factory.mktemp("anim") / "planar.html")


@pytest.fixture(scope="module")
def ur5_html(ur5, tmp_path_factory):
    t, q = swing(ur5)
    return animate(ur5, t, q, tmp_path_factory.mktemp("anim") / "ur5.html")


def test_visual_model(planar, ur5):
    assert visual_model(planar).ngeoms == 6
    meshes = visual_model(ur5)
    assert meshes.ngeoms == 7
    paths = [Path(g.meshPath) for g in meshes.geometryObjects]
    assert all(p.suffix == ".dae" and p.is_file() for p in paths)


def test_missing_mesh_names_the_file(tmp_path):
    urdf = tmp_path / "arm.urdf"
    urdf.write_text(
        '<?xml version="1.0"?><robot name="arm"><link name="base"/>'
        '<joint name="j" type="revolute"><parent link="base"/><child link="l"/><axis xyz="0 0 1"/>'
        '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint>'
        '<link name="l"><inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/>'
        '</inertial><visual><geometry><mesh filename="package://nowhere/gone.stl"/></geometry></visual></link>'
        "</robot>"
    )
    with pytest.raises(PinmpcError, match=r"arm\.urdf.*gone\.stl"):
        visual_model(load_urdf(urdf))


def test_planar_html_embeds_geometry_and_animation(planar, planar_html):
    text = planar_html.read_text(encoding="utf-8")
    assert text.startswith("<!DOCTYPE html>") and "MeshCat.Viewer" in text
    assert not re.search(r"(src|href)=\"https?:", text), "the page must not load anything from the network"
    cmds = commands(planar_html)
    objects = [c for c in cmds if c["type"] == "set_object"]
    assert len(objects) == 6
    kinds = {g["type"] for c in objects for g in c["object"]["geometries"]}
    assert {"BoxGeometry", "CylinderGeometry", "SphereGeometry"} <= kinds
    colors = {m["color"] for c in objects for m in c["object"]["materials"]}
    assert int(ORANGE[0] * 255) * 65536 + int(ORANGE[1] * 255) * 256 + int(ORANGE[2] * 255) in colors
    (anim,) = [c for c in cmds if c["type"] == "set_animation"]
    assert anim["options"]["play"] is True
    # the five visuals carried by the two joints move (the base cylinder is fixed)
    assert len(anim["animations"]) == 5
    for a in anim["animations"]:
        tracks = {tr["name"]: tr for tr in a["clip"]["tracks"]}
        assert set(tracks) == {".position", ".quaternion"}
        keys = tracks[".quaternion"]["keys"]
        assert len(keys) == 30
        assert keys[-1]["time"] / a["clip"]["fps"] == pytest.approx(1.0)
    assert cmds.index(anim) == len(cmds) - 1


def test_keys_follow_the_kinematics(planar, planar_html):
    """The animation's keys are the geometry placements Pinocchio computes."""
    t, q = swing(planar)
    gm = visual_model(planar)
    gd, data = gm.createData(), planar.model.createData()
    pin.updateGeometryPlacements(planar.model, data, gm, gd, q[7])
    (anim,) = [c for c in commands(planar_html) if c["type"] == "set_animation"]
    clip = next(a["clip"] for a in anim["animations"] if a["path"].endswith("/link2_0"))
    pos = next(tr for tr in clip["tracks"] if tr["name"] == ".position")["keys"][7]["value"]
    np.testing.assert_allclose(pos, gd.oMg[gm.getGeometryId("link2_0")].translation, atol=1e-9)


def test_ur5_html_embeds_meshes(ur5_html):
    cmds = commands(ur5_html)
    meshes = [c["object"]["object"] for c in cmds if c["type"] == "set_object"]
    assert len(meshes) == 7
    assert all(m["type"] == "_meshfile_object" and m["format"] == "dae" for m in meshes)
    assert all("COLLADA" in m["data"] for m in meshes)
    (anim,) = [c for c in cmds if c["type"] == "set_animation"]
    assert len(anim["animations"]) == 6  # every link but the fixed base


def test_fps_resamples_on_the_manifold(ur5_free_flyer, tmp_path):
    robot = ur5_free_flyer
    t, q = swing(robot, n=4, duration=0.9)
    out = animate(robot, t, q, tmp_path / "sub" / "ff.html", fps=10, loop=False)
    (anim,) = [c for c in commands(out) if c["type"] == "set_animation"]
    assert anim["options"]["repetitions"] == 1
    keys = anim["animations"][0]["clip"]["tracks"][0]["keys"]
    assert len(keys) == 10  # 0, 0.1, ..., 0.9 s


def test_single_configuration_has_no_animation(planar, tmp_path):
    out = animate(planar, [0.0], [planar.neutral()], tmp_path / "still.html")
    assert not [c for c in commands(out) if c["type"] == "set_animation"]


# --- bad input -------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("t", "q", "error", "match"),
    [
        (np.linspace(0, 1, 5), np.zeros((5, 3)), DimensionError, r"q must have shape \(5, 2\)"),
        (np.linspace(0, 1, 5), np.zeros((4, 2)), DimensionError, r"q must have shape \(5, 2\)"),
        (np.linspace(0, 1, 5), np.zeros(10), DimensionError, "q must have shape"),
        (np.zeros((5, 1)), np.zeros((5, 2)), DimensionError, "t must be a non-empty 1-D"),
        ([], np.zeros((0, 2)), DimensionError, "t must be a non-empty 1-D"),
        ([0.0, 0.5, 0.5, 1.0], np.zeros((4, 2)), ParameterError, r"t must be strictly increasing: t\[2\]"),
        ([0.0, 1.0, 0.5], np.zeros((3, 2)), ParameterError, "t must be strictly increasing"),
        ([0.0, np.nan], np.zeros((2, 2)), DimensionError, "t contains NaN"),
        ([0.0, 1.0], [[0, 0], [np.inf, 0]], DimensionError, "q contains NaN"),
        ("abc", np.zeros((1, 2)), DimensionError, "t must be a numeric"),
    ],
)
def test_bad_trajectory(planar, tmp_path, t, q, error, match):
    with pytest.raises(error, match=match):
        animate(planar, t, q, tmp_path / "x.html")
    assert not (tmp_path / "x.html").exists()


@pytest.mark.parametrize("fps", [0, -5.0, float("nan"), "30", True])
def test_bad_fps(planar, tmp_path, fps):
    with pytest.raises(ParameterError, match="fps"):
        animate(planar, [0.0, 1.0], np.zeros((2, 2)), tmp_path / "x.html", fps=fps)


# --- the page in a browser -------------------------------------------------------------


@pytest.fixture(scope="session")
def chromium():
    """Path of a Chromium binary, or skip: tests never install system packages
    (``make chromium`` does)."""
    for name in ("chromium", "chromium-browser"):
        exe = shutil.which(name)
        if exe is not None:
            return exe
    pytest.skip("chromium is not installed (`make chromium` installs Debian's package)")


def render(chromium: str, page: Path, png: Path, budget_ms: int = 2500) -> list[str]:
    """Screenshot ``page`` (800x600) after ``budget_ms`` of virtual time; return its console lines."""
    cmd = [
        chromium, "--headless", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
        "--no-first-run", "--disable-extensions", "--hide-scrollbars", "--mute-audio",
        f"--user-data-dir={png.parent / ('profile-' + png.stem)}", "--enable-logging=stderr", "--v=0",
        "--window-size=800,600", f"--virtual-time-budget={budget_ms}", f"--screenshot={png}", page.as_uri(),
    ]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=900)  # a hang's bound: under load it took over 90 s
    assert png.is_file(), f"chromium wrote no screenshot (exit {proc.returncode}): {proc.stderr[-2000:]}"
    return [line for line in proc.stderr.splitlines() if ":CONSOLE" in line]


def page_errors(console: list[str]) -> list[str]:
    """Problems the page reported: uncaught exceptions, console errors, or no 'ready' line."""
    errors = [l for l in console if "Uncaught" in l or ":ERROR:CONSOLE" in l or "WebGL context" in l]
    if not any(READY_MARKER in l for l in console):
        errors.append(f"the page never logged {READY_MARKER!r}")
    return errors


def pixels(png: Path) -> np.ndarray:
    return np.asarray(Image.open(png).convert("RGB"), dtype=np.int32)


def is_blank(img: np.ndarray) -> bool:
    """True when the picture is (nearly) one colour."""
    return len(np.unique(img.reshape(-1, 3)[::7], axis=0)) < 50 or float(img.std()) < 5.0


def near(img: np.ndarray, rgb: tuple[float, float, float], tol: float = 60.0) -> int:
    """Number of pixels within ``tol`` (0-255 units) of a lit surface of colour ``rgb``."""
    target = 255.0 * np.asarray(rgb)
    # lighting scales a diffuse colour: compare directions and allow a range of brightness
    norm = np.linalg.norm(img, axis=2, keepdims=True).clip(1.0)
    hue = img / norm * np.linalg.norm(target)
    lit = norm[..., 0] > 0.4 * np.linalg.norm(target)
    return int(np.sum((np.linalg.norm(hue - target, axis=2) < tol) & lit))


def spread(img: np.ndarray) -> np.ndarray:
    """Max minus min channel: MeshCat's blue background is never below 80, the UR5's greys are."""
    return img.max(axis=2) - img.min(axis=2)


def without_robot(page: Path, out: Path) -> Path:
    """The same page (same camera) with the robot's objects and the animation taken out."""
    kept = [c for c in commands(page) if c["type"] not in ("set_object", "set_animation")]
    packed = json.dumps([base64.b64encode(umsgpack.packb(c)).decode("ascii") for c in kept])
    text = page.read_text(encoding="utf-8")
    pattern = r"var pinmpcCommands = \[.*?\];"
    out.write_text(re.sub(pattern, lambda m: f"var pinmpcCommands = {packed};", text, count=1, flags=re.S))
    return out


@pytest.mark.browser
@pytest.mark.slow
def test_planar_page_renders_and_moves(chromium, planar_html, tmp_path):
    early, late = tmp_path / "early.png", tmp_path / "late.png"
    assert page_errors(render(chromium, planar_html, early, 2250)) == []
    assert page_errors(render(chromium, planar_html, late, 2750)) == []
    a, b = pixels(early), pixels(late)
    assert a.shape == (600, 800, 3)
    assert not is_blank(a)
    assert near(a, ORANGE) > 300 and near(b, ORANGE) > 300, "the orange link is not visible"
    moved = np.mean(np.abs(a - b).sum(axis=2) > 40)
    assert moved > 0.002, f"the arm did not move between the screenshots ({moved:.4%} of pixels changed)"


@pytest.mark.browser
@pytest.mark.slow
def test_ur5_page_renders_meshes(chromium, ur5_html, tmp_path):
    png, bare = tmp_path / "ur5.png", tmp_path / "bare.png"
    assert page_errors(render(chromium, ur5_html, png, 3000)) == []
    assert page_errors(render(chromium, without_robot(ur5_html, tmp_path / "bare.html"), bare, 1000)) == []
    img, background = pixels(png), pixels(bare)
    assert not is_blank(img) and not is_blank(background)
    robot = np.abs(img - background).sum(axis=2) > 40  # what the meshes cover
    assert robot.sum() > 2000, f"the UR5 covers only {robot.sum()} pixels"
    # the UR5's materials are greys and a greyish blue (meshes/ur5/visual/*.dae)
    greyish = np.mean(spread(img)[robot] < 45)
    assert greyish > 0.6, f"only {greyish:.0%} of the robot's pixels have the UR5's grey colours"


@pytest.mark.browser
@pytest.mark.slow
def test_checker_catches_broken_pages(chromium, planar_html, tmp_path):
    """The browser checks can fail: bad script, a corrupt command, an empty scene."""
    good = planar_html.read_text(encoding="utf-8")
    syntax = tmp_path / "syntax.html"
    syntax.write_text(good.replace("var viewer = new MeshCat.Viewer", "var viewer = new MeshCat.Viewer("))
    errors = page_errors(render(chromium, syntax, tmp_path / "syntax.png", 500))
    assert any("Uncaught SyntaxError" in e for e in errors)

    corrupt = tmp_path / "corrupt.html"
    corrupt.write_text(good.replace('var pinmpcCommands = ["', 'var pinmpcCommands = ["!!', 1))
    errors = page_errors(render(chromium, corrupt, tmp_path / "corrupt.png", 500))
    assert any("Uncaught" in e for e in errors) and any("never logged" in e for e in errors)

    png = tmp_path / "empty.png"
    assert page_errors(render(chromium, without_robot(planar_html, tmp_path / "empty.html"), png, 1000)) == []
    img = pixels(png)
    assert not is_blank(img)  # the background still renders...
    assert near(img, ORANGE) < 20  # ...but no robot, no orange: the colour check would fail


def test_blank_image_is_detected():
    flat = np.full((600, 800, 3), 128, dtype=np.int32)
    assert is_blank(flat) and near(flat, ORANGE) == 0 and spread(flat).max() == 0


def test_live_viewer(planar):

    viewer = Viewer(planar)
    try:
        assert viewer.url.startswith("http://")
        viewer.display(planar.neutral())
        t, q = swing(planar, n=5, duration=0.1)
        viewer.play(t, q, speed=2.0)
        with pytest.raises(DimensionError, match="q must have shape"):
            viewer.display([0.0])
    finally:
        viewer.close()


# --- shapes beside the robot -----------------------------------------------------------


def _shapes():
    from toolkit.shapes import Shape

    lifted = np.eye(4)
    lifted[:3, 3] = [0.5, 0.0, 0.0]
    return [
        Shape("table", "obstacles", "plane", [2.0], color=(0.5, 0.5, 0.5), opacity=0.5),
        Shape("crate", "obstacles", "box", [0.2, 0.3, 0.4], placement=lifted),
        Shape("ball", "obstacles", "sphere", [0.1], path=lambda t: np.column_stack([t, 0 * t, 0 * t + 1.0])),
        Shape("link2", "collision", "capsule", [0.05, 1.0], placement=lifted, frame="link2", opacity=0.3),
    ]


@pytest.fixture(scope="module")
def shapes_html(planar, tmp_path_factory):
    t, q = swing(planar)
    return animate(planar, t, q, tmp_path_factory.mktemp("anim") / "shapes.html", shapes=_shapes(),
                   hidden=["collision"])


def test_shapes_are_drawn_in_their_groups_and_hidden_ones_start_hidden(shapes_html):
    cmds = commands(shapes_html)
    objects = {c["path"]: c["object"] for c in cmds if c["type"] == "set_object"}
    drawn = sorted(p.removeprefix("/meshcat/") for p in objects if "/pinmpc/" in p)
    assert drawn == ["pinmpc/collision/link2/a", "pinmpc/collision/link2/b", "pinmpc/collision/link2/body",
                     "pinmpc/obstacles/ball/solid", "pinmpc/obstacles/crate/solid", "pinmpc/obstacles/table/solid"]
    crate = objects["/meshcat/pinmpc/obstacles/crate/solid"]["geometries"][0]
    assert crate["type"] == "BoxGeometry" and [crate["width"], crate["height"], crate["depth"]] == \
        pytest.approx([0.2, 0.3, 0.4])
    capsule = objects["/meshcat/pinmpc/collision/link2/body"]
    assert capsule["geometries"][0]["type"] == "CylinderGeometry"
    assert capsule["materials"][0]["transparent"] and capsule["materials"][0]["opacity"] == pytest.approx(0.3)
    hidden = [c for c in cmds if c["type"] == "set_property" and c["property"] == "visible" and "/pinmpc" in c["path"]]
    assert [(c["path"], c["value"]) for c in hidden] == [("/meshcat/pinmpc/collision", False)]


def test_moving_shapes_are_animated_where_their_frame_or_path_puts_them(planar, shapes_html):
    """The carried capsule's keys are its frame's placement times its own; the ball's its
    path; the fixed shapes have no track."""
    t, q = swing(planar)
    (anim,) = [c for c in commands(shapes_html) if c["type"] == "set_animation"]
    clips = {a["path"].removeprefix("/meshcat/"): a["clip"] for a in anim["animations"]}
    assert "pinmpc/obstacles/crate" not in clips and "pinmpc/obstacles/table" not in clips

    def key(path, k):
        return next(tr for tr in clips[path]["tracks"] if tr["name"] == ".position")["keys"][k]["value"]

    data = planar.model.createData()
    pin.framesForwardKinematics(planar.model, data, q[11])
    oMf = data.oMf[planar.model.getFrameId("link2")]
    np.testing.assert_allclose(key("pinmpc/collision/link2", 11), oMf.act(np.array([0.5, 0.0, 0.0])), atol=1e-9)
    np.testing.assert_allclose(key("pinmpc/obstacles/ball", 11), [t[11], 0.0, 1.0], atol=1e-9)


def test_shapes_of_another_robot_or_an_unknown_hidden_group_are_refused(planar, tmp_path):
    from toolkit.shapes import Shape

    t, q = swing(planar, n=3)
    with pytest.raises(ParameterError, match="'tool0' is not a frame of planar_2dof"):
        animate(planar, t, q, tmp_path / "a.html", shapes=[Shape("s", "g", "sphere", [0.1], frame="tool0")])
    with pytest.raises(ParameterError, match="hidden: no shape is in group 'collision'"):
        animate(planar, t, q, tmp_path / "a.html", shapes=_shapes()[:1], hidden="collision")
    assert not (tmp_path / "a.html").exists()
