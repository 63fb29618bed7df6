"""The grab-and-lift scene: simulator + Pepper's right arm + task, composed."""

from __future__ import annotations

import numpy as np

from pepperlift.config.scene import ArmConfig, CameraConfig, GraspConfig, SceneConfig
from pepperlift.sim.robot import PepperArm
from pepperlift.sim.world import Simulator
from pepperlift.sim.task import GrabLiftTask, WorldState, is_success


class GrabLiftScene:
    """The simulated world. ``reset(rng)`` builds a fresh one, so nothing from an earlier
    episode (contact caches, motor settings) can leak into the next: the same seed always
    gives the same episode, whatever ran before (PyBullet's restoreState does not ensure this).
    """

    def __init__(self, scene: SceneConfig, camera: CameraConfig, arm: ArmConfig, grasp: GraspConfig) -> None:
        self.config, self.camera_config, self.arm_config, self.grasp = scene, camera, arm, grasp
        self.steps_per_action = arm.steps_per_action(scene.physics_hz)
        self.max_steps_per_action = arm.max_steps_per_action(scene.physics_hz)
        self.sim: Simulator | None = None
        self._build(np.random.default_rng(0))

    def _build(self, rng: np.random.Generator) -> None:
        self.close()
        self.sim = Simulator(self.config.physics_hz, self.config.solver_iterations)
        try:
            self.arm = PepperArm(self.sim, self.arm_config, self.config.head_pitch, self.config.head_yaw,
                                 self.config.arm_only_collisions, self.config.fixed_unused_joints)
            self.task = GrabLiftTask(self.sim, self.config)
            self.arm.home()
            self.task.reset(rng)
            self.sim.step(self.config.settle_steps)
        except BaseException:
            self.close()
            raise

    def reset(self, rng: np.random.Generator) -> None:
        """A fresh world: arm at home, cubes placed from ``rng``, settled for ``settle_steps``."""
        self._build(rng)

    def act(self, command) -> int:
        """One RL action: set targets from a [-1, 1]^4 command, then simulate; return the physics steps.

        ``incremental``: ``action_duration`` of motion towards the targets. ``reach``: as long as the
        slowest joint needs to reach its target at constant speed, at most ``max_action_duration``.
        ``delta``: the command is each joint's velocity (x its speed) for ``action_duration``.
        """
        mode = self.arm_config.action_mode
        if mode == "reach":
            return self.reach(self.arm.command_to_angles(command))
        targets = self.arm.delta_targets(command) if mode == "delta" else self.arm.command_to_angles(command)
        self.move(targets, self.steps_per_action)
        return self.steps_per_action

    def reach(self, angles) -> int:
        """Drive the arm to joint ``angles`` at constant speed, for as long as the slowest joint needs
        (at most ``max_action_duration``); return the physics steps taken."""
        seconds = self.arm.travel_seconds(angles)
        steps = int(np.clip(np.ceil(seconds * self.config.physics_hz), 1, self.max_steps_per_action))
        self.move(angles, steps)
        return steps

    def move(self, angles, steps: int) -> None:
        """Drive the arm towards joint ``angles`` for ``steps`` physics steps (scripted motions)."""
        self.arm.drive(angles)
        self.sim.step(steps)

    def render(self, width: int | None = None, height: int | None = None) -> np.ndarray:
        """The mouth camera's RGB frame of the current state (camera config size by default)."""
        return self.sim.render(self.arm.camera, width or self.camera_config.width,
                               height or self.camera_config.height)

    def render_with_mask(self) -> tuple[np.ndarray, dict[str, int]]:
        """The mouth camera's frame at the camera config's size, and each body's visible pixel count."""
        return self.sim.render_with_mask(self.arm.camera, self.camera_config.width, self.camera_config.height)

    def scatter_cubes(self, rng: np.random.Generator) -> None:
        """Every cube moved to a random spot on the table or the floor (no time passes)."""
        self.task.scatter(rng)

    def hand_overlap(self, bodies) -> float:
        """The deepest overlap (m) of Pepper with any of ``bodies``, after refreshing contacts without
        stepping time."""
        self.sim.detect_collisions()
        return max(self.sim.deepest_penetration("pepper", name) for name in bodies)

    def state(self) -> WorldState:
        return self.task.state(self.arm.hand_links)

    def cube_offset(self, name: str) -> tuple[float, float]:
        """Where cube ``name`` lies now relative to its nominal place (``scene.cubes``): (dx, dy), world frame, m."""
        position, _ = self.sim.pose(name)
        nominal = next((cube.xy for cube in self.config.cubes if cube.name == name), None)
        if nominal is None:
            raise ValueError(f"no cube {name!r} in scene.cubes (there: {[cube.name for cube in self.config.cubes]})")
        return float(position[0] - nominal[0]), float(position[1] - nominal[1])

    def is_success(self) -> bool:
        return is_success(self.state(), self.grasp)

    def close(self) -> None:
        if self.sim is not None:
            self.sim.close()
            self.sim = None

    def __enter__(self) -> GrabLiftScene:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
