"""The grab-and-lift task: a table, cubes, their randomisation and the ground-truth predicate.

The predicate is a pure function of a :class:`WorldState` recorded from the
simulator, so labels, termination diagnostics and evaluation all use the same
rule and a stored state can be re-checked later without the simulator.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from pepperlift.config.scene import GraspConfig, SceneConfig
from pepperlift.sim.world import Simulator

CUBE_SIZE = 0.04
TABLE_BASE_Z = 0.68  # the table URDF's base link (its top board) centre
TABLE_TOP_Z = 0.70   # its top surface
#: A moved cube's centre above the surface it is put on (m).
CUBE_REST_HEIGHT = 0.0201
#: Where a moved cube is put on the table: x and y offsets from the table's centre (m).
TABLE_AREA = ((-0.26, 0.2), (-0.36, 0.36))
#: Where a fallen cube lies on the floor beside the table, in front of Pepper: x, and |y| (m).
FLOOR_AREA = ((0.25, 0.9), (0.45, 0.7))


@dataclass(frozen=True)
class CubeState:
    """What the predicate needs to know about one cube at one instant."""

    name: str
    position: tuple[float, float, float]
    bottom_z: float
    hand_contacts: int
    hand_links: int
    touches_table: bool


@dataclass(frozen=True)
class WorldState:
    table_top_z: float
    cubes: tuple[CubeState, ...]

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> WorldState:
        cubes = tuple(CubeState(**{**c, "position": tuple(c["position"])}) for c in data["cubes"])
        return cls(table_top_z=data["table_top_z"], cubes=cubes)


def cube_held(cube: CubeState, grasp: GraspConfig) -> bool:
    """Held: enough hand contact, from enough distinct hand links, and off the table."""
    return (cube.hand_contacts >= grasp.min_hand_contacts
            and cube.hand_links >= grasp.min_hand_links
            and not cube.touches_table)


def cube_lifted(cube: CubeState, table_top_z: float, grasp: GraspConfig) -> bool:
    return cube.bottom_z - table_top_z >= grasp.lift_height


def successful_cubes(state: WorldState, grasp: GraspConfig) -> list[str]:
    """Names of the cubes that are held by the right hand and lifted."""
    return [c.name for c in state.cubes if cube_held(c, grasp) and cube_lifted(c, state.table_top_z, grasp)]


def is_success(state: WorldState, grasp: GraspConfig) -> bool:
    """The ground-truth success predicate: some cube is held by the right hand and lifted."""
    return bool(successful_cubes(state, grasp))


class GrabLiftTask:
    """Loads the table and cubes and places them, randomised, for each episode."""

    def __init__(self, sim: Simulator, config: SceneConfig) -> None:
        self.sim = sim
        self.config = config
        # Load order = TinyRenderer's draw order: near to far (Pepper was spawned first), so
        # hidden fragments fail the depth test before they are shaded (~20 % faster frames).
        self.table_top_z = TABLE_TOP_Z
        for cube in config.cubes:
            sim.load_urdf(cube.name, "cube.urdf", (*cube.xy, self._rest_z()))
            sim.set_color(cube.name, cube.rgba)
        sim.load_urdf("table", "table.urdf", (*config.table_xy, TABLE_BASE_Z), fixed=True)
        sim.load_urdf("floor", "floor.urdf", (0.0, 0.0, 0.0), fixed=True)
        assert abs(float(sim.aabb("table")[1][2]) - TABLE_TOP_Z) < 1e-3, "table.urdf and TABLE_TOP_Z disagree"

    def _rest_z(self) -> float:
        return self.table_top_z + CUBE_SIZE / 2 + 1e-4

    def reset(self, rng: np.random.Generator) -> None:
        """Place each cube at its nominal pose plus uniform jitter drawn from ``rng`` (``SceneConfig.jitter``)."""
        jitter, yaw_jitter = np.array(self.config.jitter()), self.config.cube_jitter_yaw
        for cube in self.config.cubes:
            dx, dy = rng.uniform(-jitter, jitter) if jitter.any() else (0.0, 0.0)  # size 2: the same draws as ever
            yaw = rng.uniform(-yaw_jitter, yaw_jitter) if yaw_jitter else 0.0
            self.sim.set_pose(cube.name, (cube.xy[0] + dx, cube.xy[1] + dy, self._rest_z()), yaw)

    def scatter(self, rng: np.random.Generator) -> None:
        """Put every cube at a random spot on the table or (one in four) on the floor beside it."""
        table_x, table_y = self.config.table_xy
        for cube in self.config.cubes:
            yaw = rng.uniform(-math.pi, math.pi)
            if rng.random() < 0.25:
                (x_low, x_high), (y_low, y_high) = FLOOR_AREA
                self.sim.set_pose(cube.name, (rng.uniform(x_low, x_high), rng.uniform(-y_high, -y_low)
                                              * rng.choice([-1, 1]), CUBE_REST_HEIGHT), yaw)
            else:
                (x_low, x_high), (y_low, y_high) = TABLE_AREA
                self.sim.set_pose(cube.name, (table_x + rng.uniform(x_low, x_high), table_y + rng.uniform(y_low, y_high),
                                              TABLE_TOP_Z + CUBE_REST_HEIGHT), yaw)

    def state(self, hand_links: frozenset[int]) -> WorldState:
        """Record the predicate's inputs from the current simulator state."""
        cubes = []
        for cube in self.config.cubes:
            position, _ = self.sim.pose(cube.name)
            touching = [link for link, _ in self.sim.contacts("pepper", cube.name) if link in hand_links]
            cubes.append(CubeState(
                name=cube.name,
                position=tuple(round(float(v), 6) for v in position),
                bottom_z=round(float(self.sim.aabb(cube.name)[0][2]), 6),
                hand_contacts=len(touching),
                hand_links=len(set(touching)),
                touches_table=bool(self.sim.contacts("table", cube.name)),
            ))
        return WorldState(table_top_z=round(self.table_top_z, 6), cubes=tuple(cubes))
