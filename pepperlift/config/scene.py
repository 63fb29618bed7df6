"""The simulator's params: the scene, the camera, the arm's commands, the grasp predicate, the scripted
demonstrator and the capture (world frame: x ahead of Pepper, y to its left, z up; metres, radians)."""

from __future__ import annotations

import math
from typing import Literal

from pydantic import Field, model_validator

from pepperlift.config.base import Strict
from pepperlift.core.joints import ARM_JOINTS, ARM_LIMITS, HELD_LIMITS, POSE_JOINTS

class CubeConfig(Strict):
    """One cube on the table: nominal (x, y) of its centre in the world frame and RGBA colour."""

    name: str = Field(min_length=1, pattern=r"^[a-z][a-z0-9_]*$")
    xy: tuple[float, float]
    rgba: tuple[float, float, float, float]

    @model_validator(mode="after")
    def _colour_range(self) -> CubeConfig:
        if not all(0.0 <= c <= 1.0 for c in self.rgba):
            raise ValueError(f"rgba: components must lie in [0, 1], got {list(self.rgba)}")
        return self


#: The scene's geometry that params are checked against (world frame: x ahead of Pepper, y to its left, z up,
#: metres; tests/test_scene.py measures each in the simulator). The table top's x and y extent
#: (assets/table.urdf), a cube's edge (assets/cube.urdf), Pepper's right shoulder joint at the home pose and the
#: distance from it to the farthest finger link with the arm straight (0.452 m at home), rounded up.
TABLE_TOP_SIZE = (0.6, 0.8)
CUBE_EDGE = 0.04
RIGHT_SHOULDER_XY = (-0.057, -0.150)
ARM_REACH = 0.46


class SceneConfig(Strict):
    """Physics and object layout of the grab-and-lift scene (positions in the world frame, metres)."""

    physics_hz: int = Field(ge=60, le=1000)
    solver_iterations: int = Field(ge=1, le=500)
    table_xy: tuple[float, float]
    cubes: tuple[CubeConfig, ...] = Field(min_length=1, max_length=4)
    cube_jitter_xy: float = Field(ge=0.0, le=0.05, description="uniform +- jitter of each cube's x and y (m)")
    cube_jitter_y: float | None = Field(
        default=None, ge=0.0, le=0.1,
        description="uniform +- jitter of each cube's y (m, sideways) in place of cube_jitter_xy's; null = "
                    "cube_jitter_xy. The arm reaches sideways, not ahead: with the arm straight its fingers come "
                    "about 1.5 cm past the red cube's nominal x (docs/scene.md)")
    cube_jitter_yaw: float = Field(ge=0.0, le=math.pi, description="uniform +- jitter of each cube's yaw (rad)")
    head_pitch: float = Field(ge=HELD_LIMITS["HeadPitch"][0], le=HELD_LIMITS["HeadPitch"][1])
    head_yaw: float = Field(ge=HELD_LIMITS["HeadYaw"][0], le=HELD_LIMITS["HeadYaw"][1])
    settle_steps: int = Field(ge=0, le=5000)
    arm_only_collisions: bool = Field(description="disable collisions of Pepper's links other than the right arm")
    fixed_unused_joints: bool = Field(
        description="fix Pepper's joints the task never moves (legs, head, left arm, wheels, right elbow and wrist yaw) "
                    "at their held angles in a derived URDF: about 2x faster physics")

    @model_validator(mode="after")
    def _unique_cubes(self) -> SceneConfig:
        names = [cube.name for cube in self.cubes]
        if len(set(names)) != len(names):
            raise ValueError(f"cubes: names must be unique, got {names}")
        return self

    @model_validator(mode="after")
    def _cubes_on_the_table_apart(self) -> SceneConfig:
        """Every placement the jitter allows keeps each cube (at any yaw) on the table top and off the others."""
        radius = CUBE_EDGE / math.sqrt(2)  # the footprint's half-diagonal: its reach at any yaw
        jitter = self.jitter()
        keys = ("cube_jitter_xy", "cube_jitter_xy" if self.cube_jitter_y is None else "cube_jitter_y")
        for index, cube in enumerate(self.cubes):
            for axis, (centre, half) in enumerate(zip(self.table_xy, (size / 2 for size in TABLE_TOP_SIZE))):
                if abs(cube.xy[axis] - centre) + jitter[axis] + radius > half + 1e-9:
                    raise ValueError(
                        f"cubes.{index}.xy: {cube.name} at {list(cube.xy)} with {keys[axis]} {jitter[axis]} "
                        f"can leave the table top ({TABLE_TOP_SIZE[0]} x {TABLE_TOP_SIZE[1]} m centred at "
                        f"table_xy {list(self.table_xy)}) along {'xy'[axis]}")
        for i, first in enumerate(self.cubes):
            for j, second in enumerate(self.cubes[i + 1:], start=i + 1):
                apart = math.dist(first.xy, second.xy)
                if apart < 2 * (radius + math.hypot(*jitter)):
                    raise ValueError(f"cubes.{j}.xy: {second.name} is {apart:.3f} m from {first.name}: with "
                                     f"{' and '.join(sorted(set(keys)))} {jitter[0]}"
                                     f"{'' if keys[0] == keys[1] else f' / {jitter[1]}'} the two can overlap")
        return self

    def jitter(self) -> tuple[float, float]:
        """The +- jitter (m) of a cube's x and y: ``cube_jitter_xy``, its y replaced by ``cube_jitter_y`` when set."""
        return (self.cube_jitter_xy, self.cube_jitter_xy if self.cube_jitter_y is None else self.cube_jitter_y)


class CameraConfig(Strict):
    """Pepper's bottom (mouth) camera as the dataset sees it."""

    width: int = Field(ge=16, le=1280)
    height: int = Field(ge=12, le=960)


_JOINT = Literal[ARM_JOINTS]
_POSE_JOINT = Literal[POSE_JOINTS]


class ArmConfig(Strict):
    """How normalised [-1, 1] commands move the four right-arm joints.

    Command -1 maps to ``ranges[joint][0]`` and +1 to ``ranges[joint][1]``; each
    range must lie within the joint's limits (RHand: hand opening, 0.02 closed).
    """

    ranges: dict[_JOINT, tuple[float, float]]
    home: dict[_JOINT, float]

    joint_speed: float = Field(gt=0.0, le=10.0, description="constant speed of the three arm joints (rad/s)")
    hand_speed: float = Field(gt=0.0, le=13.0, description="constant speed of RHand's finger joints (rad/s)")
    open_hand_speed: float | None = Field(
        default=None, gt=0.0, le=10.0,
        description="speed of the three arm joints (rad/s) in a motion that starts and ends with the hand open "
                    "(above the middle of the RHand range: it can hold nothing); null: joint_speed throughout")
    action_duration: float = Field(gt=0.0, le=2.0, description="simulated seconds one incremental action lasts (s)")
    action_mode: Literal["incremental", "reach", "delta"] = Field(
        description="incremental: each action drives the joints towards its target for action_duration; "
                    "reach: the joints reach the target at constant speed, for at most max_action_duration; "
                    "delta: each command rotates its joint at command x speed for action_duration "
                    "(targets move by at most 0.1 rad, RHand 0.6, per action by default)")
    max_action_duration: float = Field(gt=0.0, le=5.0, description="longest simulated time of a reach action (s)")
    elbow_yaw: float = Field(ge=HELD_LIMITS["RElbowYaw"][0], le=HELD_LIMITS["RElbowYaw"][1], description="fixed RElbowYaw (rad)")
    wrist_yaw: float = Field(ge=HELD_LIMITS["RWristYaw"][0], le=HELD_LIMITS["RWristYaw"][1], description="fixed RWristYaw (rad)")
    hand_friction: float = Field(gt=0.0, le=5.0, description="lateral friction of the right hand's links")

    @model_validator(mode="after")
    def _within_limits(self) -> ArmConfig:
        for field in ("ranges", "home"):
            values = getattr(self, field)
            if set(values) != set(ARM_JOINTS):
                raise ValueError(f"{field}: needs exactly the joints {list(ARM_JOINTS)}, got {sorted(values)}")
        for joint, (low, high) in self.ranges.items():
            lim_low, lim_high = ARM_LIMITS[joint]
            if not lim_low <= low < high <= lim_high:
                raise ValueError(f"ranges.{joint}: [{low}, {high}] must be increasing within [{lim_low}, {lim_high}]")
        for joint, angle in self.home.items():
            lim_low, lim_high = ARM_LIMITS[joint]
            if not lim_low <= angle <= lim_high:
                raise ValueError(f"home.{joint}: {angle} is outside the joint limits [{lim_low}, {lim_high}]")
        return self

    def bounds(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """The angles that commands -1 and +1 map to, in ``ARM_JOINTS`` order."""
        return (tuple(self.ranges[joint][0] for joint in ARM_JOINTS),
                tuple(self.ranges[joint][1] for joint in ARM_JOINTS))

    def steps_per_action(self, physics_hz: int) -> int:
        return max(1, round(self.action_duration * physics_hz))

    def max_steps_per_action(self, physics_hz: int) -> int:
        return max(1, round(self.max_action_duration * physics_hz))


class GraspConfig(Strict):
    """The ground-truth success predicate (physical grasp, no attachment)."""

    lift_height: float = Field(gt=0.0, le=0.5, description="cube bottom above the table top (m)")
    min_hand_contacts: int = Field(ge=1, le=64, description="contact points between cube and right hand")
    min_hand_links: int = Field(ge=1, le=16, description="distinct right-hand links touching the cube")


class DemoConfig(Strict):
    """The scripted grab-and-lift: joint targets (rad) for each phase, run for ``phase_steps``."""

    cube: str
    open_hand: float = Field(ge=0.02, le=0.98)
    closed_hand: float = Field(ge=0.02, le=0.98)
    pre_grasp_pitch: float = Field(ge=ARM_LIMITS["RShoulderPitch"][0], le=ARM_LIMITS["RShoulderPitch"][1])
    grasp_pitch: float = Field(ge=ARM_LIMITS["RShoulderPitch"][0], le=ARM_LIMITS["RShoulderPitch"][1])
    lift_pitch: float = Field(ge=ARM_LIMITS["RShoulderPitch"][0], le=ARM_LIMITS["RShoulderPitch"][1])
    shoulder_roll: float = Field(ge=-1.56207, le=-0.00872665)
    elbow_roll: float = Field(ge=0.00872665, le=1.56207)
    miss_roll_offset: float = Field(ge=-1.0, le=1.0, description="shoulder-roll offset of the deliberate miss (rad)")
    phase_steps: int = Field(ge=1, le=5000)
    frames_per_phase: int = Field(ge=1, le=16)
    trials: int = Field(ge=1, le=1000, description="seeded repeats measuring the script's success rate")


class CaptureConfig(Strict):
    """The labelled dataset: sessions of success / non-success mouth-camera images.

    Labels come only from the ground-truth predicate on each frame's simulator state.
    """

    sessions: int = Field(ge=1, le=100)
    success_per_session: int = Field(ge=1, le=100_000)
    failure_per_session: int = Field(ge=1, le=100_000)
    workers: int = Field(ge=1, le=16, description="parallel processes, one session each")
    session_offset: dict[_POSE_JOINT, float] = Field(
        description="max |offset| (rad) of each session's arm working space, drawn per session")
    hold_ranges: dict[_POSE_JOINT, tuple[float, float]] = Field(
        description="joint ranges (rad) of the poses visited while holding a cube")
    hold_frames_per_grasp: int = Field(ge=1, le=1000)
    hold_move_steps: int = Field(ge=1, le=2000, description="physics steps between two hold frames")
    hard_frames_per_grasp: int = Field(ge=0, le=50, description="approach and drop frames kept per grasp")
    random_frames_per_episode: int = Field(ge=1, le=1000)
    near_cube_fraction: float = Field(ge=0.0, le=1.0, description="random poses aimed next to a cube")
    moved_cube_fraction: float = Field(ge=0.0, le=1.0, description="random episodes with cubes moved or fallen")
    rollout_fraction: float = Field(ge=0.0, le=1.0, description="random episodes that are rollouts of random "
                                                                "reach actions with physics (0 = none)")
    max_penetration: float = Field(ge=0.0, le=0.02, description="deepest hand/object overlap accepted (m)")
    visible_pixels: int = Field(ge=0, le=100_000, description="pixels of the held cube a success frame must show")
    max_episodes: int = Field(ge=1, le=1_000_000, description="give up on a session after this many episodes")
    sheet_samples: int = Field(ge=2, le=400, description="thumbnails on each session's contact sheet")

    @model_validator(mode="after")
    def _ranges(self) -> CaptureConfig:
        joints = set(POSE_JOINTS)
        for field in ("session_offset", "hold_ranges"):
            if set(getattr(self, field)) != joints:
                raise ValueError(f"{field}: needs exactly the joints {sorted(joints)}")
        for joint, (low, high) in self.hold_ranges.items():
            if not ARM_LIMITS[joint][0] <= low < high <= ARM_LIMITS[joint][1]:
                raise ValueError(f"hold_ranges.{joint}: [{low}, {high}] must be increasing within {ARM_LIMITS[joint]}")
        return self
