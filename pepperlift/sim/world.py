"""The only module that talks to PyBullet and qiBullet.

Bodies are addressed by name. Camera frames are rendered synchronously at the
current simulation state with one pinned renderer (TinyRenderer), so the same
state always gives the same bytes; qiBullet's background frame-extraction
threads are never started.
"""

from __future__ import annotations

import functools
import hashlib
import math
import os
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybullet

from pepperlift.sim.meshes import require_installed

ASSETS = Path(__file__).resolve().parent / "assets"
RENDERER = pybullet.ER_TINY_RENDERER


@dataclass(frozen=True)
class Joint:
    """A revolute joint of a body: PyBullet index, limits (rad), speed (rad/s) and effort limits."""

    name: str
    index: int
    lower: float
    upper: float
    max_velocity: float
    max_force: float


@dataclass(frozen=True)
class PinholeCamera:
    """A camera rigidly attached to a link: optical axis = link x, image up = link z."""

    body: str
    link: int
    hfov_deg: float
    vfov_deg: float
    near: float = 0.01
    far: float = 100.0


_FIXED_URDFS: dict[tuple, Path] = {}


def fixed_joint_urdf(source: Path, movable: tuple[str, ...], angles: dict[str, float], out_dir: Path) -> Path:
    """A copy of ``source`` whose revolute joints not named by a ``movable`` prefix are fixed at
    ``angles`` (0 rad where absent).

    Each fixed joint's origin is rotated by its angle about its axis, so the links sit where
    the revolute joint held them. Mesh paths become absolute, so the copy can live in
    ``out_dir``; its name carries a hash of its inputs and it is written atomically, so
    processes that build the same model share one file. A process remembers the files it
    made (the env rebuilds its world on every reset; parsing the URDF again costs ≈ 10 ms).
    """
    key = (str(Path(source).resolve()), tuple(movable), tuple(sorted((k, float(v)) for k, v in angles.items())),
           str(Path(out_dir).resolve()))
    known = _FIXED_URDFS.get(key)
    if known is not None and known.is_file():
        return known
    tree = ET.parse(source)
    revolute = {j.get("name"): j for j in tree.getroot().iter("joint") if j.get("type") in ("revolute", "continuous")}
    fixed = {name for name in revolute if not name.startswith(tuple(movable))}
    unmatched = [prefix for prefix in movable if not any(name.startswith(prefix) for name in revolute)]
    if unmatched:
        raise ValueError(f"{source}: no revolute joint name starts with {unmatched}")
    if set(angles) - fixed:
        raise ValueError(f"{source}: angles given for joints that are not fixed here: {sorted(set(angles) - fixed)}")
    for name, joint in revolute.items():
        if name not in fixed:
            continue
        origin = joint.find("origin")
        if origin is None:
            origin = ET.SubElement(joint, "origin")
        axis = joint.find("axis")
        axis_xyz = [float(v) for v in (axis.get("xyz") if axis is not None else "1 0 0").split()]
        rpy = [float(v) for v in origin.get("rpy", "0 0 0").split()]
        _, quaternion = pybullet.multiplyTransforms(
            [0, 0, 0], pybullet.getQuaternionFromEuler(rpy),
            [0, 0, 0], pybullet.getQuaternionFromAxisAngle(axis_xyz, float(angles.get(name, 0.0))))
        origin.set("rpy", " ".join(repr(float(v)) for v in pybullet.getEulerFromQuaternion(quaternion)))
        joint.set("type", "fixed")
    for mesh in tree.getroot().iter("mesh"):
        mesh.set("filename", str((Path(source).parent / mesh.get("filename")).resolve()))
    text = ET.tostring(tree.getroot(), encoding="unicode")
    digest = hashlib.sha256(text.encode()).hexdigest()[:16]
    target = Path(out_dir) / f"{Path(source).stem}_fixed_{digest}.urdf"
    if not target.is_file():
        target.parent.mkdir(parents=True, exist_ok=True)
        handle, staging = tempfile.mkstemp(prefix=f".{target.name}.", dir=target.parent)
        try:
            with os.fdopen(handle, "w") as out:
                out.write(text)
            os.replace(staging, target)
        except BaseException:
            Path(staging).unlink(missing_ok=True)
            raise
    _FIXED_URDFS[key] = target
    return target


class Simulator:
    """A DIRECT-mode qiBullet/PyBullet world stepped manually."""

    def __init__(self, physics_hz: int, solver_iterations: int) -> None:
        from qibullet import SimulationManager

        self._manager = SimulationManager()
        self.client = self._manager.launchSimulation(gui=False, use_shared_memory=False, auto_step=False)
        self.timestep = 1.0 / physics_hz
        pybullet.setPhysicsEngineParameter(
            fixedTimeStep=self.timestep,
            numSolverIterations=solver_iterations,
            deterministicOverlappingPairs=1,
            physicsClientId=self.client,
        )
        self._bodies: dict[str, int] = {}
        self._pepper = None

    # bodies -----------------------------------------------------------------
    def spawn_pepper(self, name: str = "pepper", movable: tuple[str, ...] | None = None,
                     fixed_angles: dict[str, float] | None = None) -> None:
        """Spawn qiBullet's Pepper (meshes must be installed); the floor is the task's own URDF.

        With ``movable`` (joint-name prefixes), every other revolute joint is made fixed at
        ``fixed_angles`` (0 rad, qiBullet's StandZero, where absent) in a derived copy of
        qiBullet's URDF (:func:`fixed_joint_urdf`); the meshes are used as installed.
        """
        folder = require_installed()  # qiBullet would otherwise wipe ~/.qibullet and wait on stdin
        if movable is None:
            self._pepper = self._manager.spawnPepper(self.client, spawn_ground_plane=False)
        else:
            from qibullet import PepperVirtual

            pepper = _fixed_joint_pepper_class()()
            pepper.description_file = str(fixed_joint_urdf(
                folder / PepperVirtual.URDF_FILE.lstrip("/"), tuple(movable), dict(fixed_angles or {}),
                folder.parent / "pepperlift"))
            pepper.loadRobot([0, 0, 0], [0, 0, 0, 1], physicsClientId=self.client)
            self._pepper = pepper
        self._bodies[name] = self._pepper.getRobotModel()

    def load_urdf(self, name: str, filename: str, position, yaw: float = 0.0, fixed: bool = False) -> None:
        """Load one of the project's URDFs (from pepperlift/sim/assets) under ``name``."""
        if name in self._bodies:
            raise ValueError(f"a body named {name!r} already exists")
        self._bodies[name] = pybullet.loadURDF(
            str(ASSETS / filename),
            list(position),
            pybullet.getQuaternionFromEuler([0.0, 0.0, yaw]),
            useFixedBase=fixed,
            physicsClientId=self.client,
        )

    def body(self, name: str) -> int:
        try:
            return self._bodies[name]
        except KeyError:
            raise KeyError(f"no body named {name!r}; known: {sorted(self._bodies)}") from None

    def set_color(self, name: str, rgba) -> None:
        pybullet.changeVisualShape(self.body(name), -1, rgbaColor=list(rgba), physicsClientId=self.client)

    def set_pose(self, name: str, position, yaw: float) -> None:
        pybullet.resetBasePositionAndOrientation(
            self.body(name), list(position), pybullet.getQuaternionFromEuler([0.0, 0.0, yaw]),
            physicsClientId=self.client,
        )
        pybullet.resetBaseVelocity(self.body(name), [0, 0, 0], [0, 0, 0], physicsClientId=self.client)

    def pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """World position (m) and quaternion (x, y, z, w) of a body's base."""
        pos, quat = pybullet.getBasePositionAndOrientation(self.body(name), physicsClientId=self.client)
        return np.asarray(pos), np.asarray(quat)

    def link_pose(self, name: str, link: int) -> tuple[np.ndarray, np.ndarray]:
        """World position and quaternion (x, y, z, w) of a link's frame, forward kinematics fresh."""
        state = pybullet.getLinkState(self.body(name), link, computeForwardKinematics=True,
                                      physicsClientId=self.client)
        return np.asarray(state[4]), np.asarray(state[5])

    def aabb(self, name: str, link: int = -1) -> tuple[np.ndarray, np.ndarray]:
        low, high = pybullet.getAABB(self.body(name), link, physicsClientId=self.client)
        return np.asarray(low), np.asarray(high)

    def set_friction(self, name: str, links, lateral: float) -> None:
        for link in links:
            pybullet.changeDynamics(self.body(name), link, lateralFriction=lateral, physicsClientId=self.client)

    # Pepper's joints (through qiBullet, which mimics the fingers from RHand) -------
    def pepper_joint(self, name: str) -> Joint:
        joint = self._pepper.joint_dict[name]
        return Joint(name, joint.getIndex(), joint.getLowerLimit(), joint.getUpperLimit(),
                     joint.getMaxVelocity(), joint.getMaxEffort())

    def pepper_angles(self, names) -> np.ndarray:
        """Joint angles (rad); for RHand/LHand the opening in [0, 1], as qiBullet reports it."""
        return np.asarray(self._pepper.getAnglesPosition(list(names)), dtype=float)

    def pepper_drive(self, names, targets, speeds) -> None:
        """Position-control Pepper joints towards ``targets`` at constant ``speeds`` (rad/s)."""
        fractions = [min(1.0, float(s) / self.pepper_joint(n).max_velocity) for n, s in zip(names, speeds)]
        self._pepper.setAngles(list(names), [float(t) for t in targets], fractions)

    def pepper_teleport(self, names, targets) -> None:
        """Set Pepper joints instantly (fingers mimicked for RHand) and hold them there."""
        body = self.body("pepper")
        for name, target in zip(names, targets):
            if name in ("RHand", "LHand"):
                fingers, values = self._pepper._mimicHand(name, float(target))
            else:
                fingers, values = [name], [float(target)]
            for finger, value in zip(fingers, values):
                index = self._pepper.joint_dict[finger].getIndex()
                pybullet.resetJointState(body, index, value, 0.0, physicsClientId=self.client)
        self._pepper.setAngles(list(names), [float(t) for t in targets], [1.0] * len(names))

    def link_indices(self, name: str) -> dict[str, int]:
        """Link name -> index for a body (a link's index equals its parent joint's)."""
        body = self.body(name)
        out = {}
        for index in range(pybullet.getNumJoints(body, physicsClientId=self.client)):
            info = pybullet.getJointInfo(body, index, physicsClientId=self.client)
            out[info[12].decode()] = index
        return out

    def disable_collisions(self, body_name: str, keep_links) -> None:
        """Make every link of a body except ``keep_links`` (and the base) collide with nothing."""
        body = self.body(body_name)
        keep = set(keep_links)
        for index in range(pybullet.getNumJoints(body, physicsClientId=self.client)):
            if index not in keep:
                pybullet.setCollisionFilterGroupMask(body, index, 0, 0, physicsClientId=self.client)

    def contacts(self, body_a: str, body_b: str) -> list[tuple[int, int]]:
        """(link of a, link of b) for each contact point between two bodies."""
        points = pybullet.getContactPoints(self.body(body_a), self.body(body_b), physicsClientId=self.client)
        return [(point[3], point[4]) for point in points]

    # time and images ----------------------------------------------------------
    def step(self, steps: int = 1) -> None:
        for _ in range(steps):
            pybullet.stepSimulation(physicsClientId=self.client)

    def pepper_camera(self, link_name: str, hfov_deg: float, vfov_deg: float) -> PinholeCamera:
        link = self._pepper.link_dict[link_name]
        return PinholeCamera("pepper", link.getParentIndex(), hfov_deg, vfov_deg)

    def _camera_matrices(self, camera: PinholeCamera) -> tuple[list[float], list[float]]:
        """PyBullet view and projection matrices (column-major) of a camera at the current state."""
        position, quaternion = self.link_pose(camera.body, camera.link)
        rotation = np.array(pybullet.getMatrixFromQuaternion(quaternion)).reshape(3, 3)
        forward, up = rotation[:, 0], rotation[:, 2]
        view = pybullet.computeViewMatrix(position, list(np.asarray(position) + forward), list(up))
        half_w = math.tan(math.radians(camera.hfov_deg) / 2) * camera.near
        half_h = math.tan(math.radians(camera.vfov_deg) / 2) * camera.near
        projection = pybullet.computeProjectionMatrix(-half_w, half_w, -half_h, half_h, camera.near, camera.far)
        return view, projection

    def render(self, camera: PinholeCamera, width: int, height: int) -> np.ndarray:
        """RGB uint8 image (height, width, 3) of the current state, rendered now."""
        return self.render_with_mask(camera, width, height)[0]

    def render_with_mask(self, camera: PinholeCamera, width: int, height: int) -> tuple[np.ndarray, dict[str, int]]:
        """RGB image and the number of pixels each named body covers (same pixels as :meth:`render`)."""
        view, projection = self._camera_matrices(camera)
        _, _, rgba, _, segmentation = pybullet.getCameraImage(
            width, height, view, projection, renderer=RENDERER, physicsClientId=self.client,
        )
        ids, counts = np.unique(np.asarray(segmentation), return_counts=True)
        by_id = dict(zip(ids.tolist(), counts.tolist()))
        pixels = {name: int(by_id.get(body, 0)) for name, body in self._bodies.items()}
        return np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[:, :, :3].copy(), pixels

    def detect_collisions(self) -> None:
        """Refresh contact points for the current configuration without advancing time."""
        pybullet.performCollisionDetection(physicsClientId=self.client)

    def deepest_penetration(self, body_a: str, body_b: str) -> float:
        """Largest overlap (m, >= 0) among the current contact points of two bodies."""
        points = pybullet.getContactPoints(self.body(body_a), self.body(body_b), physicsClientId=self.client)
        return max([0.0] + [-point[8] for point in points])

    def close(self) -> None:
        if self.client is not None:
            pybullet.disconnect(physicsClientId=self.client)
            self.client = None



@functools.cache
def _fixed_joint_pepper_class():
    from qibullet import PepperVirtual

    class PepperWithFixedJoints(PepperVirtual):
        """qiBullet's Pepper on a URDF with some joints fixed: postures skip the joints it lacks."""

        def goToPosture(self, posture_name, percentage_speed):
            for posture in (self.P_STAND, self.P_STAND_INIT, self.P_STAND_ZERO, self.P_CROUCH):
                if posture.isPostureName(posture_name):
                    pairs = [(n, v) for n, v in zip(posture.getPostureJointNames(), posture.getPostureJointValues())
                             if n in self.joint_dict]
                    self.setAngles([n for n, _ in pairs], [v for _, v in pairs], percentage_speed)
                    return True
            return False

    return PepperWithFixedJoints
