"""Capture labelled mouth-camera images, one session at a time.

Every saved frame's label is the ground-truth predicate evaluated on the simulator
state of that very frame. Episodes propose frames meant for one class; a frame whose
ground truth disagrees, or that is not wanted any more, is dropped and sampling goes
on (re-sampling), so the counts per class are exact.

Frames come from two kinds of episodes, all randomness drawn from one generator per
episode (``default_rng([seed, session, episode])``):

- grasp episodes: the scripted grab-and-lift, then a walk through random *hold* poses
  while the hand keeps the cube (success frames, kept only when the held cube's centre
  is inside the image); the approach, the closing hand and a final drop give hard
  non-success frames (hand on or around a cube that is not lifted);
- random episodes: the arm teleported to random poses (some aimed next to a cube, some
  with cubes moved on the table or fallen to the floor); poses whose hand overlaps the
  table or a cube by more than ``max_penetration`` are re-drawn. Contacts are refreshed
  without stepping time, so the cubes stay where they were placed;
- rollout episodes (``rollout_fraction`` of the random ones): random reach actions with
  physics, as a policy moves the arm, so the hand pushes and knocks the cubes; their frames
  are the non-success images a policy meets (a reward model trained without them scored
  5 % of random-rollout frames >= 0.5 with no cube lifted).

Each session's arm working space is shifted by a session-specific offset, so a split by
session tests generalisation to an unseen working space.
"""

from __future__ import annotations

import json
import time
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image

from pepperlift.config.params import Params
from pepperlift.core.dataset import INDEX_NAME, LABELS
from pepperlift.sim.demo import aim_roll, grab_and_lift
from pepperlift.core.io import atomic_write_bytes, png_bytes, staged_folder, write_png
from pepperlift.core.joints import ARM_JOINTS, POSE_JOINTS, clip_to_limits
from pepperlift.sim.scene import GrabLiftScene
from pepperlift.core.sheets import SUCCESS_COLOUR, captioned_grid
from pepperlift.sim.task import WorldState, is_success

SHEET_NAME = "contact_sheet.png"


class CaptureError(RuntimeError):
    """A session could not be filled; the message says which class ran short."""


@dataclass(frozen=True)
class Sample:
    kind: str
    intended: int  # the class this frame was proposed for
    image: np.ndarray
    state: WorldState
    angles: tuple[float, ...]
    label: int
    episode: int


def session_offsets(params: Params, session: int) -> dict[str, float]:
    """The session's shift of the arm working space (rad per joint), drawn from the seed."""
    rng = np.random.default_rng([params.seed, session, 1_000_003])
    limits = params.capture.session_offset
    return {joint: float(rng.uniform(-limits[joint], limits[joint])) for joint in POSE_JOINTS}


class SessionSampler:
    """Proposes labelled frames for one capture session."""

    def __init__(self, params: Params, session: int) -> None:
        self.params, self.session = params, session
        self.capture = params.capture
        self.offsets = session_offsets(params, session)
        self.scene = GrabLiftScene(params.scene, params.camera, params.arm, params.grasp)

    def close(self) -> None:
        self.scene.close()

    # helpers ----------------------------------------------------------------
    def _sample(self, kind: str, episode: int) -> Sample | None:
        """The current frame, labelled by the predicate; for a hold frame, None unless the
        held cube shows at least ``visible_pixels`` pixels (not hidden by the hand or off-image)."""
        state = self.scene.state()
        image, pixels = self.scene.render_with_mask()
        if kind == "hold":
            held = [c.name for c in state.cubes if c.hand_contacts]
            if not any(pixels[name] >= self.capture.visible_pixels for name in held):
                return None
        angles = tuple(round(float(a), 6) for a in self.scene.arm.angles())
        return Sample(kind, int(kind == "hold"), image, state, angles, int(is_success(state, self.params.grasp)),
                      episode)

    def _pose(self, joint: str, low: float, high: float, rng: np.random.Generator) -> float:
        return clip_to_limits(joint, rng.uniform(low, high) + self.offsets[joint])

    # grasp episodes ------------------------------------------------------------
    def grasp_episode(self, episode: int, rng: np.random.Generator, want_hard: bool) -> Iterator[Sample]:
        """Scripted grasp, then hold poses (success), with approach/close/drop frames (non-success)."""
        demo = self.params.demo
        self.scene.reset(rng)
        hard_left = self.capture.hard_frames_per_grasp if want_hard else 0
        for phase in grab_and_lift(self.scene, demo):
            if phase in ("descend", "close") and hard_left and rng.random() < 0.5:
                hard_left -= 1
                yield self._sample(f"approach_{phase}", episode)
        if not self.scene.is_success():
            return
        ranges = self.capture.hold_ranges
        hand = demo.closed_hand
        for _ in range(self.capture.hold_frames_per_grasp):
            target = [self._pose("RShoulderPitch", *ranges["RShoulderPitch"], rng),
                      self._pose("RElbowRoll", *ranges["RElbowRoll"], rng),
                      hand,
                      self._pose("RShoulderRoll", *ranges["RShoulderRoll"], rng)]
            self.scene.move(target, self.capture.hold_move_steps)
            if not self.scene.is_success():
                break
            sample = self._sample("hold", episode)
            if sample is not None:
                yield sample
        if hard_left:
            angles = self.scene.arm.angles()
            angles[ARM_JOINTS.index("RHand")] = demo.open_hand
            for _ in range(min(2, hard_left)):
                self.scene.move(angles, self.capture.hold_move_steps)
                yield self._sample("drop", episode)

    # random episodes --------------------------------------------------------------
    def _random_angles(self, rng: np.random.Generator) -> list[float]:
        arm = self.params.arm
        hand = float(rng.uniform(*arm.ranges["RHand"]))
        if rng.random() < self.capture.near_cube_fraction:  # aimed next to / onto a cube
            demo = self.params.demo
            cube = self.params.scene.cubes[int(rng.integers(len(self.params.scene.cubes)))]
            nominal = next(c for c in self.params.scene.cubes if c.name == demo.cube)
            roll = aim_roll(demo, cube.xy[1] - nominal.xy[1]) + rng.normal(0.0, 0.12)
            return [clip_to_limits("RShoulderPitch", demo.grasp_pitch - abs(rng.normal(0.0, 0.1))),
                    clip_to_limits("RElbowRoll", demo.elbow_roll + abs(rng.normal(0.0, 0.15))), hand,
                    clip_to_limits("RShoulderRoll", roll)]
        return [self._pose(j, *arm.ranges[j], rng) if j != "RHand" else hand for j in ARM_JOINTS]

    def rollout_episode(self, episode: int, rng: np.random.Generator) -> Iterator[Sample]:
        """Random reach actions with physics (the policies' own kind of motion): the hand sweeps
        through arbitrary poses and pushes, topples or knocks the cubes off the table."""
        for _ in range(self.capture.random_frames_per_episode):
            self.scene.reach(self.scene.arm.command_to_angles(rng.uniform(-1.0, 1.0, 4)))
            yield self._sample("rollout", episode)

    def random_episode(self, episode: int, rng: np.random.Generator) -> Iterator[Sample]:
        """Teleported random arm poses (no time passes), cubes sometimes moved or fallen; or, for
        ``rollout_fraction`` of the episodes, a rollout of random reach actions."""
        self.scene.reset(rng)
        if self.capture.rollout_fraction and rng.random() < self.capture.rollout_fraction:
            yield from self.rollout_episode(episode, rng)
            return
        kind = "random_arm"
        if rng.random() < self.capture.moved_cube_fraction:
            self.scene.scatter_cubes(rng)
            kind = "cube_moved"
        obstacles = ["table"] + [cube.name for cube in self.params.scene.cubes]
        for _ in range(self.capture.random_frames_per_episode):
            for _attempt in range(50):
                self.scene.arm.teleport(self._random_angles(rng))
                overlap = self.scene.hand_overlap(obstacles)
                if overlap <= self.capture.max_penetration:
                    break
            else:
                continue
            yield self._sample(kind, episode)


def capture_session(params: Params, session: int, out_dir: Path) -> dict:
    """Fill ``out_dir`` with one session; return its summary.

    The session is written to a temporary sibling folder and renamed into place when
    complete, so an interrupted capture never leaves a partial session at ``out_dir``.
    """
    capture = params.capture
    need = {1: capture.success_per_session, 0: capture.failure_per_session}
    start = time.perf_counter()
    records, kinds, thumbs = [], Counter(), {0: [], 1: []}
    with staged_folder(out_dir) as staging:
        sampler = SessionSampler(params, session)
        try:
            for label in LABELS.values():
                (staging / label).mkdir()
            for episode in range(capture.max_episodes):
                if not any(need.values()):
                    break
                rng = np.random.default_rng([params.seed, session, episode])
                if need[1]:
                    proposals = sampler.grasp_episode(episode, rng, want_hard=need[0] > 0)
                else:
                    proposals = sampler.random_episode(episode, rng)
                for sample in proposals:
                    if sample.label != sample.intended or need[sample.label] == 0:
                        continue  # re-sample: ground truth disagrees, or this class is full
                    need[sample.label] -= 1
                    name = f"{LABELS[sample.label]}/{len(records):05d}.png"
                    atomic_write_bytes(staging / name, png_bytes(sample.image))
                    records.append({
                        "file": name, "label": sample.label, "kind": sample.kind, "session": session,
                        "episode": sample.episode, "seed": [params.seed, session, sample.episode],
                        "joint_angles": dict(zip(ARM_JOINTS, sample.angles)),
                        "cubes": {c.name: list(c.position) for c in sample.state.cubes},
                        "state": sample.state.to_dict(),
                    })
                    kinds[sample.kind] += 1
                    thumbs[sample.label].append((thumbnail(sample.image), f"{LABELS[sample.label]} {sample.kind}"))
            if any(need.values()):
                raise CaptureError(
                    f"session {session}: still {need[1]} success and {need[0]} failure images short after "
                    f"capture.max_episodes={capture.max_episodes} episodes")
        finally:
            sampler.close()
        index = "".join(json.dumps(record, sort_keys=True) + "\n" for record in records)
        atomic_write_bytes(staging / INDEX_NAME, index.encode())
        write_png(staging / SHEET_NAME, contact_sheet(_spread(thumbs[1], capture.sheet_samples // 2)
                                                      + _spread(thumbs[0], capture.sheet_samples - capture.sheet_samples // 2)))
    return {
        "session": session, "success": capture.success_per_session, "failure": capture.failure_per_session,
        "kinds": dict(sorted(kinds.items())), "offsets": session_offsets(params, session),
        "seconds": round(time.perf_counter() - start, 2),
    }


def thumbnail(image: np.ndarray, scale: int = 2) -> np.ndarray:
    height, width = image.shape[0] // scale, image.shape[1] // scale
    return np.asarray(Image.fromarray(image).resize((width, height), Image.Resampling.BILINEAR))


def _spread(items: list, count: int) -> list:
    """``count`` items evenly spaced over the list (all of them if it is shorter)."""
    if len(items) <= count:
        return items
    return [items[int(i)] for i in np.linspace(0, len(items) - 1, count)]


def contact_sheet(items: list[tuple[np.ndarray, str]], columns: int = 8) -> Image.Image:
    """Thumbnails in a grid, each captioned; success captions green."""
    tiles = [(image, label, SUCCESS_COLOUR if label.startswith("success") else (70, 70, 70))
             for image, label in items]
    return captioned_grid(tiles, columns, caption_height=14, text_offset=(3, 1))
