"""Pepper's right arm: normalised commands, joint targets at constant speed, the mouth camera."""

from __future__ import annotations

import numpy as np

from pepperlift.config.scene import ArmConfig
from pepperlift.core.joints import ARM_JOINTS
from pepperlift.sim.world import PinholeCamera, Simulator

#: Pepper's bottom ("mouth") camera and its field of view as qiBullet defines it.
BOTTOM_CAMERA_LINK = "CameraBottom_optical_frame"
BOTTOM_CAMERA_FOV_DEG = (56.3, 43.7)
#: Links of the right hand that can hold a cube.
HAND_LINK_PREFIXES = ("RFinger", "RThumb", "r_gripper", "r_wrist")
#: Links that keep their collisions when ``arm_only_collisions`` is on.
ARM_LINK_PREFIXES = HAND_LINK_PREFIXES + ("RShoulder", "RBicep", "RElbow", "RForeArm")
#: Joints that move when ``fixed_unused_joints`` is on: the four controlled ones and the
#: right hand's fingers, which qiBullet drives from RHand. Every other joint is fixed.
MOVABLE_JOINT_PREFIXES = ARM_JOINTS + ("RFinger", "RThumb")


class PepperArm:
    """qiBullet's Pepper with the four controlled right-arm joints."""

    def __init__(self, sim: Simulator, config: ArmConfig, head_pitch: float, head_yaw: float,
                 arm_only_collisions: bool, fixed_unused_joints: bool = False) -> None:
        self.sim = sim
        self.config = config
        self._fixed = {"HeadPitch": head_pitch, "HeadYaw": head_yaw,
                       "RElbowYaw": config.elbow_yaw, "RWristYaw": config.wrist_yaw}
        if fixed_unused_joints:  # these four at their configured angles, the rest at qiBullet's StandZero (0)
            sim.spawn_pepper("pepper", MOVABLE_JOINT_PREFIXES, self._fixed)
            self._fixed = {}
        else:
            sim.spawn_pepper("pepper")
        links = sim.link_indices("pepper")
        self.hand_links = frozenset(i for n, i in links.items() if n.startswith(HAND_LINK_PREFIXES))
        sim.set_friction("pepper", sorted(self.hand_links), config.hand_friction)
        if arm_only_collisions:
            sim.disable_collisions("pepper", [i for n, i in links.items() if n.startswith(ARM_LINK_PREFIXES)])
        self.camera: PinholeCamera = sim.pepper_camera(BOTTOM_CAMERA_LINK, *BOTTOM_CAMERA_FOV_DEG)
        self.low, self.high = map(np.array, config.bounds())
        self.speeds = np.array([config.hand_speed if j == "RHand" else config.joint_speed for j in ARM_JOINTS])

    def home(self) -> None:
        """Teleport the arm to its home pose and hold head, elbow yaw and wrist yaw (unless fixed in the URDF)."""
        names = list(ARM_JOINTS) + list(self._fixed)
        angles = [self.config.home[j] for j in ARM_JOINTS] + list(self._fixed.values())
        self.sim.pepper_teleport(names, angles)
        self.targets = np.array([self.config.home[j] for j in ARM_JOINTS], dtype=float)

    def delta_targets(self, command) -> np.ndarray:
        """``delta`` actions: the last targets moved by command x speed x ``action_duration``, within the ranges."""
        step = np.clip(np.asarray(command, dtype=float), -1.0, 1.0) * self.speeds * self.config.action_duration
        return np.clip(self.targets + step, self.low, self.high)

    def command_to_angles(self, command) -> np.ndarray:
        """Map a command in [-1, 1]^4 (clipped) to target angles within the configured ranges."""
        command = np.clip(np.asarray(command, dtype=float), -1.0, 1.0)
        return self.low + (command + 1.0) * 0.5 * (self.high - self.low)

    def angles_to_command(self, angles) -> np.ndarray:
        return 2.0 * (np.asarray(angles, dtype=float) - self.low) / (self.high - self.low) - 1.0

    def speeds_towards(self, targets) -> np.ndarray:
        """The four joints' constant speeds (rad/s) on the way to ``targets``: ``joint_speed`` (RHand:
        ``hand_speed``), or ``open_hand_speed`` for the three arm joints where it is set and the hand is open now
        and at ``targets`` (above the middle of its range: it holds nothing). Read from the arm's own joints only."""
        fast = self.config.open_hand_speed
        if fast is None:  # the default: no joint read on the env step's path
            return self.speeds
        hand = ARM_JOINTS.index("RHand")
        if min(self.angles()[hand], float(np.asarray(targets)[hand])) <= 0.5 * (self.low[hand] + self.high[hand]):
            return self.speeds
        speeds = np.full(len(ARM_JOINTS), float(fast))
        speeds[hand] = self.config.hand_speed
        return speeds

    def travel_seconds(self, targets) -> float:
        """Time the slowest of the four joints needs to reach ``targets`` at its constant speed
        (:meth:`speeds_towards`; RHand: its opening's change at ``hand_speed``, which qiBullet maps ~1:1 to finger
        radians)."""
        return float(np.max(np.abs(np.asarray(targets, dtype=float) - self.angles()) / self.speeds_towards(targets)))

    def drive(self, angles) -> None:
        """Set joint targets; the joints rotate towards them at :meth:`speeds_towards` as the sim steps."""
        speeds = self.speeds_towards(angles)
        self.targets = np.asarray(angles, dtype=float)
        self.sim.pepper_drive(ARM_JOINTS, angles, speeds)

    def teleport(self, angles) -> None:
        self.targets = np.asarray(angles, dtype=float)
        self.sim.pepper_teleport(ARM_JOINTS, angles)

    def angles(self) -> np.ndarray:
        """Current angles of the four joints (RHand as its opening)."""
        return self.sim.pepper_angles(ARM_JOINTS)
