"""The PyBullet world: a ROSbot-sized kinematic body, a 2D LiDAR, a floor camera, odometry, ground truth.

The body is moved exactly (unicycle) each substep and checked against the obstacles and walls with
``getClosestPoints``; a move that would overlap one is refused and counted as a collision, so the
robot stops at it like a real one does. The world is deliberately small in bodies: the floor, the
painted line, the obstacles and the walls are one mesh or compound shape each, which keeps a control
tick (130 rays, one 32x32 TinyRenderer image, the substeps) at a couple of milliseconds.
"""

from __future__ import annotations

import contextlib
import functools
import math
import os
import sys
import threading
from collections.abc import Callable
from dataclasses import dataclass
from types import ModuleType
from typing import Any

import numpy as np

from lira_hw import library_noise
from lira_hw.config import Config
from lira_hw.errors import ConfigError, DeviceError, DriverNotAvailable
from lira_hw.geometry import unicycle, wrap_angle
from lira_hw.interfaces import Frame, Odometry, Scan, Twist
from sim.world import WALL_SHADE, Obstacle, WorldSpec, world_from_config

ROBOT_RGBA, QUERY_RGBA = [0.8, 0.15, 0.1, 1.0], [0.1, 0.3, 0.9, 1.0]
HIDDEN_RGBA = [0.0, 0.0, 0.0, 0.0]  # TinyRenderer skips a fully transparent shape
FINISH = 0.3  # [m] the course is done when the robot is this close to the end of the line


@dataclass(frozen=True)
class RobotSpec:
    """Footprint, height and limits of the ROSbot-sized body."""

    length: float = 0.20
    width: float = 0.23
    height: float = 0.20
    max_linear: float = 0.20
    max_angular: float = math.radians(210.0)


@dataclass(frozen=True)
class LidarSpec:
    """A 2D LiDAR centred on the body: beams evenly over ``fov`` centred ahead, rays from ``range_min``."""

    beams: int = 130
    fov: float = math.radians(130.0)
    range_min: float = 0.15
    range_max: float = 12.0
    height: float = 0.26


@dataclass(frozen=True)
class CameraSpec:
    """A small camera at the front of the body looking down at the floor ahead.

    Wide and shallow enough that the line stays in view while the robot passes an obstacle on it:
    a view with neither the line nor an obstacle in it says nothing about which way to turn.
    """

    size: int = 32
    height: float = 0.20
    forward: float = 0.10
    pitch: float = math.radians(40.0)
    fov_deg: float = 75.0


@dataclass(frozen=True)
class GroundTruth:
    """What only the simulator knows: the true pose, where it is on the course, and collisions.

    ``distance`` is signed (left of the centre line positive), ``clearance`` is the gap between the
    body and the nearest obstacle or wall (inf without any), ``collision`` says the last control period
    hit something and ``collisions`` counts contact episodes since the start.
    """

    stamp: float
    world: str
    seed: int
    x: float
    y: float
    yaw: float
    distance: float
    progress: float
    course_length: float
    collision: bool
    collisions: int
    done: bool
    clearance: float = math.inf


def _serialised(method: Callable[..., Any]) -> Callable[..., Any]:
    """Run ``method`` under the world's lock: PyBullet is not thread-safe, and one world may be read
    by several device threads while another steps it."""

    @functools.wraps(method)
    def locked(self: SimWorld, *args: Any, **kwargs: Any) -> Any:
        with self.lock:
            return method(self, *args, **kwargs)

    return locked


def import_pybullet() -> ModuleType:
    """``pybullet`` (loaded without its build-time line on stderr), or ``DriverNotAvailable`` naming
    the extra that brings it."""
    try:
        return library_noise.quiet_import("pybullet")
    except ImportError as exc:
        raise DriverNotAvailable(
            f"the simulation needs {exc.name}; install it with: pip install 'lira-hw[sim]'"
        ) from None


class SimWorld:
    """One PyBullet world (DIRECT, or GUI on request) with the robot in it, advanced by ``step()``.

    ``command`` is the twist the wheels execute; devices read ``scan()``, ``image()`` and
    ``odometry()``, which are computed once per state and cached. ``clock()`` is the sim time.
    Every method that touches PyBullet holds ``lock``, so device threads may share one world.
    Hooks added with ``on_substep`` run before every substep (the base's watchdog).
    """

    def __init__(
        self,
        spec: WorldSpec,
        *,
        period: float = 0.2,
        substeps: int = 10,
        gui: bool = False,
        robot: RobotSpec = RobotSpec(),
        lidar: LidarSpec = LidarSpec(),
        camera: CameraSpec = CameraSpec(),
        odom_noise: float = 0.0,
    ) -> None:
        self.spec, self.robot, self.lidar, self.camera = spec, robot, lidar, camera
        self.period = float(period)
        self.substeps = int(substeps)
        self.odom_noise = float(odom_noise)
        self.gui = gui
        self.command = Twist()
        self._hooks: list[Callable[[], Any]] = []
        self._rng = np.random.default_rng([spec.seed, 7])
        self._n_sub = 0
        self._x, self._y, self._yaw = spec.start
        self._odom = (0.0, 0.0, 0.0, 0.0, 0.0)  # x, y, yaw, linear, angular in the odom frame
        self._progress = 0.0
        self._collided = False  # the last control period hit something
        self._in_contact = False
        self.collisions = 0
        self._cache: dict[str, Any] = {}
        self.lock = threading.RLock()
        self._p = import_pybullet()
        self._closed = False
        self._cid = self._connect(gui)
        try:
            self._build()
        except Exception:
            self.close()
            raise
        self._place_robot()

    @classmethod
    def from_config(cls, config: Config, spec: WorldSpec | None = None) -> SimWorld:
        """The world of ``[sim]`` (or ``spec``), with the control period and limits of the config; refused
        when its LiDAR sees less than the policy's scan takes (the rest would read as free)."""
        sim, base = config["sim"], config["base"]
        scan = float(config["observation"]["lidar_fov_deg"])
        if float(sim["lidar_fov_deg"]) < scan:
            raise ConfigError(
                "sim.lidar_fov_deg",
                f"the simulated LiDAR's {sim['lidar_fov_deg']} degrees cannot fill the policy's scan of "
                f"{scan} (observation.lidar_fov_deg): set both",
            )
        return cls(
            spec or world_from_config(config),
            period=1.0 / config["teach"]["rate"],
            substeps=sim["substeps"],
            gui=sim["gui"],
            robot=RobotSpec(max_linear=base["max_linear"], max_angular=base["max_angular"]),
            lidar=LidarSpec(
                beams=sim["lidar_beams"],
                fov=math.radians(sim["lidar_fov_deg"]),
                range_min=sim["lidar_range_min"],
                range_max=config["lidar"]["range_max"],
            ),
            camera=CameraSpec(
                size=config["observation"]["image_size"],
                pitch=math.radians(sim["camera_pitch_deg"]),
                fov_deg=sim["camera_fov_deg"],
            ),
            odom_noise=sim["odom_noise"],
        )

    # -- building

    def _connect(self, gui: bool) -> int:
        p = self._p
        if gui and sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
            # PyBullet's GUI would end the whole process when it finds no X server
            raise DeviceError("the PyBullet GUI needs a display (DISPLAY is not set); run without --gui")
        cid = p.connect(p.GUI if gui else p.DIRECT)
        if cid < 0:
            raise DeviceError("PyBullet could not open its GUI (no display?); run without --gui")
        if gui:
            p.configureDebugVisualizer(p.COV_ENABLE_GUI, 0, physicsClientId=cid)
        return cid

    def _build(self) -> None:
        p, cid, spec = self._p, self._cid, self.spec
        pts = np.array(spec.centre)
        lo, hi = pts.min(0) - 15.0, pts.max(0) + 15.0
        floor = [[lo[0], lo[1], 0.0], [hi[0], lo[1], 0.0], [hi[0], hi[1], 0.0], [lo[0], hi[1], 0.0]]
        self._visual_body(floor, [0, 1, 2, 0, 2, 3], _grey(spec.floor_shade))
        if spec.painted:
            self._visual_body(*ribbon(spec, z=0.001), _grey(spec.line_shade))
        self._solids = [  # the bodies the robot can hit: the obstacles, the walls
            self._solid_body(group, shade)
            for group, shade in ((spec.obstacles, spec.obstacle_shade), (spec.walls, WALL_SHADE))
            if group
        ]
        r = self.robot
        half = [r.length / 2, r.width / 2, (r.height - 0.02) / 2]
        self._body_z = 0.02 + half[2]
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=cid)
        vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=ROBOT_RGBA, physicsClientId=cid)
        self._robot = p.createMultiBody(0, col, vis, physicsClientId=cid)
        self._robot_rgba = ROBOT_RGBA
        lid = self.lidar
        self._beam_angles = np.linspace(-lid.fov / 2, lid.fov / 2, lid.beams)
        self._proj = p.computeProjectionMatrixFOV(self.camera.fov_deg, 1.0, 0.02, 3.0, physicsClientId=cid)

    def _solid_body(self, solids: tuple[Obstacle, ...], shade: float) -> int:
        """One body of obstacles (or walls): a mesh to see, a compound shape to hit."""
        p, cid = self._p, self._cid
        verts, idx = prisms(solids)
        visual = p.createVisualShape(
            p.GEOM_MESH, vertices=verts, indices=idx, rgbaColor=_grey(shade), physicsClientId=cid
        )
        return p.createMultiBody(0, obstacle_shapes(p, cid, solids), visual, physicsClientId=cid)

    def _visual_body(self, verts: list, idx: list, rgba: list[float]) -> int:
        p, cid = self._p, self._cid
        vis = p.createVisualShape(
            p.GEOM_MESH, vertices=verts, indices=idx, rgbaColor=rgba, physicsClientId=cid
        )
        return p.createMultiBody(0, -1, vis, physicsClientId=cid)

    def _place_robot(self) -> None:
        self._p.resetBasePositionAndOrientation(
            self._robot,
            [self._x, self._y, self._body_z],
            [0.0, 0.0, math.sin(self._yaw / 2), math.cos(self._yaw / 2)],
            physicsClientId=self._cid,
        )

    # -- time and stepping

    def clock(self) -> float:
        """Sim time [s]: substeps done times the substep length (no float drift)."""
        return self._n_sub * self.period / self.substeps

    @property
    def time(self) -> float:
        """Sim time [s]."""
        return self.clock()

    def on_substep(self, hook: Callable[[], Any]) -> None:
        """Call ``hook()`` before every substep (a base's watchdog on the sim clock)."""
        self._hooks.append(hook)

    @_serialised
    def step(self, substeps: int | None = None) -> None:
        """Advance one control period (or ``substeps`` substeps): the wheels execute ``command``.

        The body moves each substep and stops at obstacles; ``collision`` then covers this call.
        """
        dt = self.period / self.substeps
        self._collided = False
        for _ in range(self.substeps if substeps is None else substeps):
            for hook in self._hooks:
                hook()
            v = min(max(self.command.linear, -self.robot.max_linear), self.robot.max_linear)
            w = min(max(self.command.angular, -self.robot.max_angular), self.robot.max_angular)
            self._integrate_odometry(v, w, dt)
            if v != 0.0 or w != 0.0:
                self._move(v, w, dt)
            self._n_sub += 1
        self._cache.clear()
        self._progress = self.spec.line.project(self._x, self._y, near=self._progress).progress
        if self.gui:
            self._p.resetDebugVisualizerCamera(
                1.5, math.degrees(self._yaw) - 90, -45, [self._x, self._y, 0], physicsClientId=self._cid
            )

    def _move(self, v: float, w: float, dt: float) -> None:
        old = self._x, self._y, self._yaw
        self._x, self._y, self._yaw = unicycle(*old, v, w, dt)
        self._place_robot()
        if self._touching():
            self._x, self._y, self._yaw = old
            self._place_robot()
            self._collided = True
            if not self._in_contact:
                self.collisions += 1
            self._in_contact = True
        else:
            self._in_contact = False

    def _touching(self) -> bool:
        return any(
            pt[8] <= 0.0
            for body in self._solids
            for pt in self._p.getClosestPoints(self._robot, body, 0.0, physicsClientId=self._cid)
        )

    def _integrate_odometry(self, v: float, w: float, dt: float) -> None:
        if self.odom_noise > 0.0:
            ev, ew = self._rng.normal(0.0, self.odom_noise, 2)
            v, w = v * (1.0 + ev), w * (1.0 + ew)
        x, y, yaw, _, _ = self._odom
        self._odom = (*unicycle(x, y, yaw, v, w, dt), v, w)

    # -- sensors

    @_serialised
    def scan(self) -> Scan:
        """The LiDAR's scan of the current state: a miss is inf, hits lie in [range_min, range_max]."""
        if "scan" not in self._cache:
            lid = self.lidar
            ranges = self.cast(
                self._x, self._y, lid.height, self._yaw + self._beam_angles, lid.range_min, lid.range_max
            )
            hit = np.isfinite(ranges)
            self._cache["scan"] = Scan(
                stamp=self.clock(),
                angle_min=float(self._beam_angles[0]),
                angle_increment=float(self._beam_angles[1] - self._beam_angles[0]) if lid.beams > 1 else 0.0,
                ranges=ranges.astype(np.float32),
                intensities=np.where(hit, 47.0, 0.0).astype(np.float32),
                range_min=lid.range_min,
                range_max=lid.range_max,
                scan_time=self.period,
            )
        return self._cache["scan"]

    @_serialised
    def cast(self, x: float, y: float, z: float, angles: np.ndarray, near: float, far: float) -> np.ndarray:
        """Horizontal ray lengths from (x, y, z) along world ``angles``; inf: nothing in [near, far]."""
        angles = np.asarray(angles, dtype=np.float64)
        dirs = np.stack([np.cos(angles), np.sin(angles), np.zeros_like(angles)], 1)
        origin = np.array([x, y, z])
        hits = self._p.rayTestBatch(
            (origin + near * dirs).tolist(), (origin + far * dirs).tolist(), physicsClientId=self._cid
        )
        fraction = np.array([h[2] for h in hits])
        hit = np.array([h[0] >= 0 for h in hits], dtype=bool)
        return np.where(hit, near + fraction * (far - near), np.inf)

    @property
    def pose(self) -> tuple[float, float, float]:
        """The body's true pose (x, y, yaw)."""
        return self._x, self._y, self._yaw

    @_serialised
    def image(self) -> Frame:
        """The floor camera's mono8 image of the current state: floor, line, obstacles and walls in
        their world's shades."""
        if "image" not in self._cache:
            p, cam = self._p, self.camera
            c, s = math.cos(self._yaw), math.sin(self._yaw)
            eye = [self._x + cam.forward * c, self._y + cam.forward * s, cam.height]
            reach = math.cos(cam.pitch)
            target = [eye[0] + reach * c, eye[1] + reach * s, cam.height - math.sin(cam.pitch)]
            view = p.computeViewMatrix(eye, target, [0, 0, 1], physicsClientId=self._cid)
            with self._robot_hidden():
                _, _, rgba, _, _ = p.getCameraImage(
                    cam.size,
                    cam.size,
                    view,
                    self._proj,
                    renderer=p.ER_TINY_RENDERER,
                    shadow=0,
                    lightAmbientCoeff=1.0,
                    lightDiffuseCoeff=0.0,
                    lightSpecularCoeff=0.0,
                    flags=p.ER_NO_SEGMENTATION_MASK,
                    physicsClientId=self._cid,
                )
            rgb = np.asarray(rgba, dtype=np.uint16).reshape(cam.size, cam.size, 4)
            gray = (77 * rgb[..., 0] + 150 * rgb[..., 1] + 29 * rgb[..., 2]) >> 8
            self._cache["image"] = Frame(self.clock(), gray.astype(np.uint8))
        return self._cache["image"]

    @contextlib.contextmanager
    def _robot_hidden(self) -> Any:
        """The robot's own body made invisible for its camera's render.

        The camera sits on the body's front top edge, where it cannot see the body; but two corners of
        the box then lie on the camera plane, and TinyRenderer (no near-plane clipping) projects them
        to huge or NaN pixel coordinates and rasterises for minutes. A hidden body is skipped.
        """
        self._recolour(HIDDEN_RGBA)
        try:
            yield
        finally:
            self._recolour(self._robot_rgba)

    def _recolour(self, rgba: list[float]) -> None:
        self._p.changeVisualShape(self._robot, -1, rgbaColor=rgba, physicsClientId=self._cid)

    @_serialised
    def odometry(self) -> Odometry:
        """Wheel odometry (with the configured relative noise) in the odom frame, from the start pose."""
        x, y, yaw, v, w = self._odom
        return Odometry(self.clock(), x, y, wrap_angle(yaw), v, w)

    @_serialised
    def clearance(self) -> float:
        """Gap between the body and the nearest obstacle or wall [m] (inf with none within 3 m)."""
        gaps = [
            pt[8]
            for body in self._solids
            for pt in self._p.getClosestPoints(self._robot, body, 3.0, physicsClientId=self._cid)
        ]
        return max(0.0, min(gaps, default=math.inf))

    @_serialised
    def ground_truth(self) -> GroundTruth:
        """The true state now (cached until the next step)."""
        if "truth" not in self._cache:
            spec = self.spec
            proj = spec.line.project(self._x, self._y, near=self._progress)
            self._cache["truth"] = GroundTruth(
                stamp=self.clock(),
                world=spec.name,
                seed=spec.seed,
                x=self._x,
                y=self._y,
                yaw=wrap_angle(self._yaw),
                distance=proj.distance,
                progress=proj.progress,
                course_length=spec.length,
                collision=self._collided,
                collisions=self.collisions,
                done=proj.progress >= spec.length - FINISH,
                clearance=self.clearance(),
            )
        return self._cache["truth"]

    @_serialised
    def set_pose(self, x: float, y: float, yaw: float) -> None:
        """Put the robot somewhere (tests, scenarios); collisions are not checked for the jump."""
        self._x, self._y, self._yaw = float(x), float(y), float(yaw)
        self._progress = self.spec.line.project(self._x, self._y).progress
        self._place_robot()
        self._cache.clear()

    @_serialised
    def indicate(self, querying: bool) -> None:
        """Show a query in the GUI: the body turns blue while the robot asks the human."""
        if self.gui:
            self._robot_rgba = QUERY_RGBA if querying else ROBOT_RGBA
            self._recolour(self._robot_rgba)

    # -- lifecycle

    @property
    def closed(self) -> bool:
        """True once ``close()`` was called: the devices on this world have lost it."""
        return self._closed

    @_serialised
    def close(self) -> None:
        """Disconnect from PyBullet; idempotent."""
        if not self._closed:
            self._closed = True
            with contextlib.suppress(Exception):
                self._p.disconnect(physicsClientId=self._cid)

    def __enter__(self) -> SimWorld:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _grey(shade: float) -> list[float]:
    """An opaque grey of ``shade`` (0 black, 1 white) as PyBullet's RGBA."""
    return [shade, shade, shade, 1.0]


# PyBullet keeps a reference to every list and number it is handed as mesh or shape data and never
# releases them, so a world rebuilt lap after lap leaked its meshes (0.2 MB a paper-course). The mesh
# lists are made once per course and handed over again: nothing new is kept. Never mutate them.
_MESHES = 16  # courses whose meshes are kept


@functools.lru_cache(maxsize=_MESHES)
def ribbon(spec: WorldSpec, z: float) -> tuple[list[list[float]], list[int]]:
    """Triangle mesh of the painted line: a strip ``line_width`` wide along the centre line.

    Straights and wide arcs need few vertices: the strip keeps only those that hold the line within
    3 mm, which makes the camera's render several times cheaper (TinyRenderer shades every triangle).
    """
    keep = spec.line.simplified(0.003)
    pts, normals = spec.line.points[keep], spec.line.normals()[keep]
    half = spec.line_width / 2
    left, right = pts + half * normals, pts - half * normals
    verts = np.empty((2 * len(pts), 3))
    verts[0::2, :2], verts[1::2, :2], verts[:, 2] = left, right, z
    i = 2 * np.arange(len(pts) - 1)
    idx = np.stack([i, i + 1, i + 2, i + 1, i + 3, i + 2], 1)
    return verts.tolist(), idx.reshape(-1).tolist()


@functools.lru_cache(maxsize=_MESHES)
def prisms(obstacles: tuple[Obstacle, ...], sides: int = 16) -> tuple[list[list[float]], list[int]]:
    """One triangle mesh of every obstacle: boxes as 4-sided prisms, cylinders as ``sides``-sided ones."""
    verts: list[list[float]] = []
    idx: list[int] = []
    for o in obstacles:
        if o.shape == "cylinder":
            a = np.linspace(0, 2 * math.pi, sides, endpoint=False)
            ring = np.stack([o.x + o.width / 2 * np.cos(a), o.y + o.width / 2 * np.sin(a)], 1)
        else:
            c, s = math.cos(o.yaw), math.sin(o.yaw)
            corners = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]]) * [o.length / 2, o.width / 2]
            ring = corners @ np.array([[c, s], [-s, c]]) + [o.x, o.y]
        n, base = len(ring), len(verts)
        verts += [[px, py, 0.0] for px, py in ring] + [[px, py, o.height] for px, py in ring]
        for k in range(n):
            a0, a1 = base + k, base + (k + 1) % n
            idx += [a0, a1, a1 + n, a0, a1 + n, a0 + n]
        for k in range(1, n - 1):
            idx += [base + n, base + n + k, base + n + k + 1]
    return verts, idx


def obstacle_shapes(p: ModuleType, cid: int, obstacles: tuple[Obstacle, ...]) -> int:
    """One compound collision shape of every obstacle."""
    return p.createCollisionShapeArray(**_obstacle_shape_args(p, obstacles), physicsClientId=cid)


@functools.lru_cache(maxsize=_MESHES)
def _obstacle_shape_args(p: ModuleType, obstacles: tuple[Obstacle, ...]) -> dict[str, list[Any]]:
    return {
        "shapeTypes": [p.GEOM_CYLINDER if o.shape == "cylinder" else p.GEOM_BOX for o in obstacles],
        "halfExtents": [[o.length / 2, o.width / 2, o.height / 2] for o in obstacles],
        "radii": [o.width / 2 for o in obstacles],
        "lengths": [o.height for o in obstacles],
        "collisionFramePositions": [[o.x, o.y, o.height / 2] for o in obstacles],
        "collisionFrameOrientations": [
            [0.0, 0.0, math.sin(o.yaw / 2), math.cos(o.yaw / 2)] for o in obstacles
        ],
    }
