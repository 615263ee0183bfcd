"""Robot visualisation: visual geometry, a live MeshCat viewer, standalone HTML animations.

Three entry points, all built on Pinocchio's ``MeshcatVisualizer`` so that the
geometry (primitives, .dae/.stl/.obj meshes, URDF colours) is converted one way only:

* :func:`visual_model` -- the robot's VISUAL ``pinocchio.GeometryModel``.
* :class:`Viewer` -- a live viewer in the browser (starts a MeshCat server on demand).
* :func:`animate` -- one self-contained HTML file that plays a motion with no server.

Both draw :class:`Shape` solids beside the robot (obstacles, the robot's collision
primitives): fixed in the world, carried by a robot frame, or moving along a path of
time. Each sits in MeshCat's tree under ``pinmpc/<group>/<name>``, so MeshCat's controls
show or hide a group (``hidden`` groups start hidden).

:func:`animate` records the MeshCat commands (``set_object``, ``set_transform``,
``set_property``, ``set_animation``) instead of sending them to a server, packs them
with msgpack like MeshCat does, and embeds them as base64 strings in a page that also
inlines MeshCat's own viewer script (``meshcat/viewer/dist/main.min.js``). Meshes are
embedded in the commands, so the file plays anywhere.

meshcat is imported lazily: importing this module does not need it. Units are SI
(seconds, metres).
"""

from __future__ import annotations

import base64
import html
import json
import logging
import math
import time
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from .exceptions import DimensionError, ParameterError, PinmpcError
from .results import atomic_write
from .robot import Robot
from .shapes import Shape, check_shapes, draw_shapes, shape_placements
from .validation import as_matrix, as_vector

logger = logging.getLogger(__name__)

__all__ = ["Viewer", "animate", "visual_model"]

# Vertical field of view of MeshCat's default camera, degrees.
_CAMERA_FOV_DEG = 75.0
# Console line the page logs once every command is handled (tests look for it).
READY_MARKER = "pinmpc-animation: ready"
def visual_model(robot: Robot) -> pin.GeometryModel:
    """The robot's VISUAL geometry, ``package://`` meshes resolved through ``robot.package_dirs``.

    Raises:
        PinmpcError: naming the URDF and Pinocchio's message when a mesh cannot be found
            or the geometry cannot be built.
    """
    dirs = [str(folder) for folder in robot.package_dirs]
    try:
        return pin.buildGeomFromUrdf(
            robot.model, str(robot.urdf_path), pin.GeometryType.VISUAL, package_dirs=dirs
        )
    except (ValueError, RuntimeError) as exc:  # Pinocchio raises these from C++
        raise PinmpcError(
            f"{robot.urdf_path}: cannot build the visual geometry of '{robot.name}' "
            f"(searched {', '.join(dirs) or 'no package dirs'}): {exc}"
        ) from None


def _in_chart(robot: Robot, q: Any, ndim: int) -> Any:
    """``q`` in the robot's chart: configurations of Pinocchio's URDF model (continuous
    joints as (cos θ, sin θ), ``robot.manifold_nq`` columns) are mapped to their angles,
    unwrapped along a motion; anything else is returned as given (checked by the caller)."""
    if robot.manifold_nq != robot.nq and np.ndim(q) == ndim and np.shape(q)[-1] == robot.manifold_nq:
        return robot.configuration_in_chart(q)
    return q


def _trajectory(robot: Robot, t: Any, q: Any) -> tuple[np.ndarray, np.ndarray]:
    """Check a timed motion: t (N,) strictly increasing seconds, q (N, nq) (or (N, manifold_nq),
    see :func:`_in_chart`)."""
    try:
        times = np.asarray(t, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise DimensionError(f"t must be a numeric 1-D array of times in seconds: {exc}") from None
    if times.ndim != 1 or times.size == 0:
        raise DimensionError(f"t must be a non-empty 1-D array of times, got shape {times.shape}")
    if not np.all(np.isfinite(times)):
        raise DimensionError("t contains NaN or infinite values")
    steps = np.diff(times)
    if np.any(steps <= 0.0):
        i = int(np.argmax(steps <= 0.0))
        raise ParameterError(
            f"t must be strictly increasing: t[{i + 1}] = {times[i + 1]} <= t[{i}] = {times[i]}"
        )
    configs = as_matrix(_in_chart(robot, q, 2), (times.size, robot.nq), "q")
    return times, configs


def _resample(robot: Robot, t: np.ndarray, q: np.ndarray, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """Samples at ``fps`` over [t0, tN], interpolated on the configuration manifold."""
    n = int(math.floor((t[-1] - t[0]) * fps + 1e-9)) + 1
    times = t[0] + np.arange(n) / fps
    if times[-1] < t[-1] - 1e-9:
        times = np.append(times, t[-1])
    out = np.empty((times.size, robot.nq))
    for k, tk in enumerate(times):
        i = min(int(np.searchsorted(t, tk, side="right")) - 1, t.size - 2)
        if i < 0:  # a single sample
            out[k] = q[0]
            continue
        alpha = float(np.clip((tk - t[i]) / (t[i + 1] - t[i]), 0.0, 1.0))
        out[k] = pin.interpolate(robot.model, q[i], q[i + 1], alpha)
    return times, out


def _load_scene(viz: Any, root: str) -> None:
    """Load the visual model into ``viz``; geometry Pinocchio cannot convert is logged."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        viz.loadViewerModel(rootNodeName=root)
    failed = [w for w in caught if issubclass(w.category, UserWarning)]
    for w in failed:
        logger.warning("visualisation: %s", w.message)
    if viz.visual_model.ngeoms and len(failed) >= viz.visual_model.ngeoms:
        raise PinmpcError(f"none of the {viz.visual_model.ngeoms} visual geometries could be displayed")


def _import_meshcat() -> Any:
    """meshcat, imported on first use (its ZMQ server module warns about pyzmq: hushed)."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            import meshcat
            import meshcat.visualizer  # noqa: F401  (pulls in zmq)
    except ImportError as exc:
        raise PinmpcError(f"meshcat is not installed (pip install meshcat): {exc}") from None
    return meshcat


def _meshcat_visualizer(robot: Robot, geometry: pin.GeometryModel) -> Any:
    _import_meshcat()
    from pinocchio.visualize import MeshcatVisualizer

    return MeshcatVisualizer(robot.model, None, geometry)


class Viewer:
    """A live MeshCat viewer of a robot (a MeshCat server is started unless one is given).

    Args:
        robot: the robot to show.
        shapes: solids drawn beside it (:class:`Shape`: obstacles, collision primitives).
        hidden: groups of shapes that start hidden (MeshCat's controls show them).
        open: open the viewer page in the web browser.
        zmq_url: URL of a running ``meshcat-server``; default: start one.
    """

    def __init__(self, robot: Robot, *, shapes: Sequence[Shape] = (), hidden: Sequence[str] = (),
                 open: bool = False, zmq_url: str | None = None) -> None:
        self.shapes, self._hidden = check_shapes(robot, shapes, hidden)
        meshcat = _import_meshcat()
        self.robot = robot
        self._viz = _meshcat_visualizer(robot, visual_model(robot))
        self._viz.initViewer(viewer=meshcat.Visualizer(zmq_url=zmq_url), open=open)
        _load_scene(self._viz, robot.name)
        draw_shapes(self._viz.viewer, self.shapes, self._hidden)
        self.display(robot.neutral())
        logger.info("MeshCat viewer of '%s' at %s", robot.name, self.url)

    @property
    def url(self) -> str:
        """Address of the viewer page."""
        return str(self._viz.viewer.url())

    def display(self, q: Any, t: float = 0.0) -> None:
        """Show the robot at configuration ``q`` (nq,), or (manifold_nq,) with the continuous
        joints as (cos θ, sin θ); moving shapes where they are at time ``t`` (s)."""
        q = as_vector(_in_chart(self.robot, q, 1), self.robot.nq, "q")
        self._viz.display(q)
        if self.shapes:
            placements = shape_placements(self.robot, self.shapes, q[None, :], np.array([float(t)]))[0]
            for shape, M in zip(self.shapes, placements):
                self._viz.viewer[shape.node].set_transform(M)

    def play(self, t: Any, q: Any, *, speed: float = 1.0) -> None:
        """Play a motion in real time: ``q[k]`` (N, nq) is shown at time ``t[k]`` (N,) s.

        Args:
            speed: playback rate (2.0 plays twice as fast).
        """
        times, configs = _trajectory(self.robot, t, q)
        if not (math.isfinite(speed) and speed > 0.0):
            raise ParameterError(f"speed must be a positive number, got {speed}")
        start = time.perf_counter()
        for tk, qk in zip(times - times[0], configs):
            delay = tk / speed - (time.perf_counter() - start)
            if delay > 0.0:
                time.sleep(delay)
            self.display(qk, tk)

    def close(self) -> None:
        """Stop the MeshCat server this viewer started, if any."""
        proc = getattr(self._viz.viewer.window, "server_proc", None)
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.wait()


class _Recorder:
    """Stands in for MeshCat's ZMQ window: keeps the lowered commands instead of sending them."""

    def __init__(self) -> None:
        self.commands: list[dict[str, Any]] = []
        self.web_url = ""

    def send(self, command: Any) -> None:
        self.commands.append(command.lower())


def _bounds(robot: Robot, geometry: pin.GeometryModel, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Corners (m) of an axis-aligned box holding the visuals over the whole motion."""
    corners = []  # local AABB corners of each visual (coal's meshes are already scaled)
    for obj in geometry.geometryObjects:
        try:
            obj.geometry.computeLocalAABB()
            box = obj.geometry.aabb_local
            lo_g, hi_g = np.asarray(box.min_, dtype=np.float64), np.asarray(box.max_, dtype=np.float64)
            grid = np.array(np.meshgrid(*zip(lo_g, hi_g), indexing="ij")).reshape(3, -1)
        except (AttributeError, RuntimeError, TypeError):
            grid = np.zeros((3, 1))
        corners.append(grid)
    data, gdata = robot.model.createData(), geometry.createData()
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for qk in q:
        pin.updateGeometryPlacements(robot.model, data, geometry, gdata, qk)
        for gid, grid in enumerate(corners):
            M = gdata.oMg[gid]
            world = np.asarray(M.rotation) @ grid + np.asarray(M.translation)[:, None]
            lo, hi = np.minimum(lo, world.min(axis=1)), np.maximum(hi, world.max(axis=1))
    if not np.all(np.isfinite(lo)):
        return -np.ones(3), np.ones(3)
    return lo, hi


def _view_direction(extent: np.ndarray) -> np.ndarray:
    """Unit vector from the target to the camera: across the plane of a flat motion."""
    thin = int(np.argmin(extent))
    if extent[thin] < 0.25 * float(np.max(extent)):
        d = {0: (1.0, -0.2, 0.35), 1: (0.2, -1.0, 0.35), 2: (0.0, -0.5, 1.0)}[thin]
    else:
        d = (1.0, 0.7, 0.6)
    v = np.asarray(d, dtype=np.float64)
    return v / np.linalg.norm(v)


def _frame_commands(lo: np.ndarray, hi: np.ndarray) -> list[dict[str, Any]]:
    """Commands that centre the scene on the box [lo, hi] and aim MeshCat's camera at it."""
    from meshcat.commands import SetProperty, SetTransform
    from meshcat.path import Path as MeshcatPath

    center = (lo + hi) / 2.0
    shift = np.eye(4, dtype=np.float64)
    shift[:3, 3] = -center  # the orbit controls turn about the origin: move the scene there
    cmds = [SetTransform(shift, MeshcatPath((name,))).lower() for name in ("meshcat", "Grid", "Axes")]
    # Distance at which every corner of the box lies inside the (vertical) field of view.
    back = _view_direction(hi - lo)
    right = np.cross(back, (0.0, 0.0, 1.0))
    right = right / np.linalg.norm(right) if np.linalg.norm(right) > 1e-9 else np.array([1.0, 0.0, 0.0])
    up = np.cross(right, back)
    half = np.array(np.meshgrid(*zip(lo - center, hi - center), indexing="ij")).reshape(3, -1)
    tan = math.tan(math.radians(_CAMERA_FOV_DEG) / 2.0)
    lateral = np.maximum(np.abs(right @ half), np.abs(up @ half))
    distance = max(float(np.max(back @ half + 1.1 * lateral / tan)), 0.1)
    x, y, z = (distance * back).tolist()
    camera = MeshcatPath(("Cameras", "default", "rotated", "<object>"))
    cmds.append(SetProperty("position", [x, z, -y], camera).lower())  # three.js is y-up
    cmds.append(SetProperty("far", max(100.0, 20.0 * distance), camera).lower())
    return cmds


def _animation_command(
    viz: Any, robot: Robot, times: np.ndarray, q: np.ndarray, loop: bool, shapes: Sequence[Shape] = ()
) -> dict[str, Any]:
    """A MeshCat ``set_animation`` of every moving visual and shape: position and quaternion tracks."""
    from meshcat.animation import Animation, AnimationClip, AnimationTrack
    from meshcat.commands import SetAnimation

    clip_fps = 30.0  # MeshCat keys are frames at the clip's rate: frame = fps * time
    frames = ((times - times[0]) * clip_fps).tolist()
    geometry, gdata = viz.visual_model, viz.visual_model.createData()
    data = robot.model.createData()
    moving = [g for g, obj in enumerate(geometry.geometryObjects) if obj.parentJoint != 0]
    positions: dict[Any, list[list[float]]] = {g: [] for g in moving}
    quats: dict[Any, list[list[float]]] = {g: [] for g in moving}
    for qk in q:
        pin.updateGeometryPlacements(robot.model, data, geometry, gdata, qk)
        for g in moving:
            M = gdata.oMg[g]
            xyzw = np.asarray(pin.Quaternion(M.rotation).coeffs(), dtype=np.float64)
            if quats[g] and float(np.dot(xyzw, quats[g][-1])) < 0.0:
                xyzw = -xyzw  # keep the shortest path between keys
            positions[g].append(np.asarray(M.translation, dtype=np.float64).tolist())
            quats[g].append(xyzw.tolist())
    animation = Animation(default_framerate=clip_fps)
    nodes = {g: viz.viewer[viz.getViewerNodeName(geometry.geometryObjects[g], pin.GeometryType.VISUAL)]
             for g in moving}
    moving_shapes = [shape for shape in shapes if shape.moving]
    if moving_shapes:
        placements = shape_placements(robot, moving_shapes, q, times)
        for i, shape in enumerate(moving_shapes):
            key = ("shape", i)
            nodes[key] = viz.viewer[shape.node]
            positions[key], quats[key] = [], []
            for M in placements[:, i]:
                xyzw = np.asarray(pin.Quaternion(M[:3, :3]).coeffs(), dtype=np.float64)
                if quats[key] and float(np.dot(xyzw, quats[key][-1])) < 0.0:
                    xyzw = -xyzw
                positions[key].append(M[:3, 3].tolist())
                quats[key].append(xyzw.tolist())
    for key, node in nodes.items():
        animation.clips[node.path] = AnimationClip(
            tracks={
                "position": AnimationTrack("position", "vector3", list(frames), positions[key]),
                "quaternion": AnimationTrack("quaternion", "quaternion", list(frames), quats[key]),
            },
            fps=clip_fps,
        )
    return SetAnimation(animation, play=True, repetitions=math.inf if loop else 1).lower()


def _banner(text: str | None) -> str:
    if not text:
        return ""
    return ('<div id="pinmpc-banner" style="position: absolute; z-index: 1; padding: 4px 8px; '
            f'font: 14px sans-serif; background: rgba(255, 255, 255, 0.8)">{html.escape(text)}</div>\n')


def _page(title: str, commands: Sequence[dict[str, Any]], banner: str | None = None) -> str:
    """The standalone HTML: MeshCat's viewer script inlined, commands as base64 msgpack;
    ``banner``: a line of text over the viewer."""
    import umsgpack

    meshcat = _import_meshcat()
    script = Path(meshcat.__file__).resolve().parent / "viewer" / "dist" / "main.min.js"
    if not script.is_file():
        raise PinmpcError(f"MeshCat's viewer script is missing: {script}")
    viewer_js = script.read_text(encoding="utf-8").replace("</script", "<\\/script")
    packed = [base64.b64encode(umsgpack.packb(c)).decode("ascii") for c in commands]
    return f"""<!DOCTYPE html>
<html>
<head><meta charset="utf-8"><title>{html.escape(title)}</title>
<style>body {{ margin: 0; }} #meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}</style>
</head>
<body>
{_banner(banner)}<div id="meshcat-pane"></div>
<script>{viewer_js}</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
var pinmpcCommands = {json.dumps(packed)};
pinmpcCommands.forEach(function (b64) {{
  var raw = atob(b64), bytes = new Uint8Array(raw.length);
  for (var i = 0; i < raw.length; i++) bytes[i] = raw.charCodeAt(i);
  viewer.handle_command_bytearray(bytes);
}});
console.log("{READY_MARKER} " + pinmpcCommands.length + " commands");
</script>
</body>
</html>
"""


def animate(
    robot: Robot,
    t: Any,
    q: Any,
    path: str | Path,
    *,
    fps: float | None = None,
    loop: bool = True,
    title: str | None = None,
    shapes: Sequence[Shape] = (),
    hidden: Sequence[str] = (),
) -> Path:
    """Write ONE standalone HTML file that plays the motion ``q(t)`` in a browser, no server.

    Args:
        robot: the robot to animate.
        t: (N,) strictly increasing times in seconds.
        q: (N, nq) configurations, ``q[k]`` at ``t[k]``; for a robot with continuous joints
            also (N, manifold_nq), Pinocchio's (cos θ, sin θ) layout, unwrapped into the
            angle chart (:meth:`~toolkit.robot.Robot.configuration_in_chart`).
        path: the HTML file to write (parent folders are created).
        fps: resample the motion at this rate (Hz), interpolating on the configuration
            manifold (in the angle chart for continuous joints, so a joint turning past π
            keeps turning); default: one key per sample of ``t`` (the browser interpolates).
        loop: repeat the motion forever; else play it once.
        title: shown above the viewer and as the page title (e.g. a failed run says
            FAILED there); default: the robot's name.
        shapes: solids drawn beside the robot (:class:`Shape`), moving ones animated with it.
        hidden: groups of shapes that start hidden (the page's MeshCat controls show them).

    Returns:
        The path written.

    Raises:
        DimensionError: t is not 1-D, q is not (N, nq), or either holds NaN/inf.
        ParameterError: t is not strictly increasing, fps is not positive, or a shape is
            not a :class:`Shape` of this robot.
        PinmpcError: the visual geometry cannot be loaded.
    """
    shapes, hidden = check_shapes(robot, shapes, hidden)
    times, configs = _trajectory(robot, t, q)
    if fps is not None:
        if isinstance(fps, bool) or not (isinstance(fps, (int, float)) and math.isfinite(fps) and fps > 0.0):
            raise ParameterError(f"fps must be a positive number of frames per second, got {fps!r}")
        times, configs = _resample(robot, times, configs, float(fps))

    meshcat = _import_meshcat()
    recorder = _Recorder()
    viz = _meshcat_visualizer(robot, visual_model(robot))
    viz.initViewer(viewer=meshcat.Visualizer(window=recorder))
    _load_scene(viz, robot.name)
    viz.display(configs[0])
    draw_shapes(viz.viewer, shapes, hidden)
    lo, hi = _bounds(robot, viz.visual_model, configs)
    if shapes:
        placements = shape_placements(robot, shapes, configs, times)
        for i, shape in enumerate(shapes):
            viz.viewer[shape.node].set_transform(placements[0, i])
            if shape.kind != "plane":  # a table's slab would push the camera away
                reach = float(np.max(shape.size))
                lo = np.minimum(lo, placements[:, i, :3, 3].min(axis=0) - reach)
                hi = np.maximum(hi, placements[:, i, :3, 3].max(axis=0) + reach)
    commands = list(recorder.commands) + _frame_commands(lo, hi)
    if times.size > 1:
        commands.append(_animation_command(viz, robot, times, configs, loop, shapes))

    page = _page(title or f"{robot.name} - pinmpc animation", commands, banner=title)
    out = atomic_write(path, lambda tmp: tmp.write_text(page, encoding="utf-8"))
    logger.info(
        "wrote %s: %d frames over %.3f s, %d commands, %.1f MB",
        out, times.size, times[-1] - times[0], len(commands), out.stat().st_size / 1e6,
    )
    return out
