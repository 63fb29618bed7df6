"""Scripted grab-and-lift, and the filmstrip that shows it with the ground-truth flag per frame."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from PIL import Image

from pepperlift.config.scene import DemoConfig
from pepperlift.core.joints import ROLL_REACH, clip_to_limits
from pepperlift.sim.scene import GrabLiftScene
from pepperlift.core.sheets import SUCCESS_COLOUR, captioned_grid
from pepperlift.sim.task import WorldState, is_success


@dataclass(frozen=True)
class DemoFrame:
    phase: str
    image: np.ndarray
    state: WorldState
    success: bool


def aim_roll(demo: DemoConfig, cube_dy: float, miss: bool = False) -> float:
    """Shoulder roll (rad) that brings the open hand over a cube displaced sideways by ``cube_dy``."""
    roll = demo.shoulder_roll + cube_dy / ROLL_REACH + (demo.miss_roll_offset if miss else 0.0)
    return clip_to_limits("RShoulderRoll", roll)


def demo_phases(demo: DemoConfig, cube_dy: float = 0.0, miss: bool = False) -> list[tuple[str, list[float]]]:
    """Joint targets (RShoulderPitch, RElbowRoll, RHand, RShoulderRoll) of each scripted phase.

    ``cube_dy`` is the cube's sideways offset from its nominal position; the shoulder
    roll aims at it. The deliberate miss adds ``miss_roll_offset`` so the hand
    closes beside the cube instead of around it.
    """
    roll = aim_roll(demo, cube_dy, miss)
    return [
        ("open", [demo.pre_grasp_pitch, demo.elbow_roll, demo.open_hand, roll]),
        ("descend", [demo.grasp_pitch, demo.elbow_roll, demo.open_hand, roll]),
        ("close", [demo.grasp_pitch, demo.elbow_roll, demo.closed_hand, roll]),
        ("lift", [demo.lift_pitch, demo.elbow_roll, demo.closed_hand, roll]),
        ("hold", [demo.lift_pitch, demo.elbow_roll, demo.closed_hand, roll]),
    ]


def grab_and_lift(scene: GrabLiftScene, demo: DemoConfig, miss: bool = False) -> Iterator[str]:
    """Play the script from the scene's current state; yield the phase after each chunk of steps.

    Each phase is split into ``demo.frames_per_phase`` chunks, so a caller can look at (or
    render) the scene between chunks.
    """
    cube = next(c for c in scene.state().cubes if c.name == demo.cube)
    nominal = next(c for c in scene.config.cubes if c.name == demo.cube)
    chunk = max(1, demo.phase_steps // demo.frames_per_phase)
    for phase, angles in demo_phases(demo, cube.position[1] - nominal.xy[1], miss):
        for _ in range(demo.frames_per_phase):
            scene.move(angles, chunk)
            yield phase


def run_grab_and_lift(scene: GrabLiftScene, demo: DemoConfig, rng: np.random.Generator,
                      miss: bool = False) -> list[DemoFrame]:
    """Reset the scene from ``rng``, play the script, and record frames with their ground truth."""
    scene.reset(rng)
    frames = [_frame(scene, "start")]
    frames += [_frame(scene, phase) for phase in grab_and_lift(scene, demo, miss)]
    return frames


def _frame(scene: GrabLiftScene, phase: str) -> DemoFrame:
    state = scene.state()
    return DemoFrame(phase, scene.render(), state, is_success(state, scene.grasp))


def filmstrip(frames: list[DemoFrame], columns: int = 6, caption_height: int = 18,
              extra: list[str] | None = None) -> Image.Image:
    """A grid of the frames, each captioned with its phase, ground-truth flag and ``extra`` text."""
    tiles = []
    for index, frame in enumerate(frames):
        label = f"{index:02d} {frame.phase}  GT success: {'YES' if frame.success else 'no'}"
        if extra:
            label += f"  {extra[index]}"
        tiles.append((frame.image, label, SUCCESS_COLOUR if frame.success else (60, 60, 60)))
    return captioned_grid(tiles, columns, caption_height, text_offset=(4, 3))
