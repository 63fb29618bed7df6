"""Hard examples for a second classifier round: frames the first reward model over-scores.

A policy trained on the reward model is an optimiser of it: exploration finds the poses it pays for
by mistake (its false positives) long before it finds a real lift. This module runs that optimiser
first, cheaply, without a policy: episodes of reach actions with physics (as the policies move the
arm), where each action is, with probability ``exploit``, a Gaussian step from the best-scored
command of the episode so far, otherwise uniform. Every frame the round-1 model scores at least
``min_probability`` is kept, labelled by the simulator's ground truth (as VICE adds its online
negatives); the classifier is then retrained with these frames added to its training sessions.
Frames go to a capture-like folder (``session_XX/{failure,success}/*.png`` + ``index.jsonl``), so
:func:`pepperlift.core.dataset.load_split` reads them like a capture session.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pepperlift.reward.classifier import predict_logits, success_probability
from pepperlift.config.learning import MiningConfig
from pepperlift.config.params import Params
from pepperlift.core.dataset import INDEX_NAME, LABELS, preprocess
from pepperlift.core.io import atomic_write_bytes, png_bytes
from pepperlift.core.joints import ARM_JOINTS
from pepperlift.reward.model import load_keras
from pepperlift.sim.scene import GrabLiftScene

#: Seed streams: episode ``e`` of the mining draws from ``default_rng([seed, MINING_STREAM, e])``, the
#: audit (fresh episodes, the same search against each round's model) from ``AUDIT_STREAM``.
MINING_STREAM, AUDIT_STREAM = 7_000_001, 7_000_002

Scorer = Callable[[np.ndarray], float]


@dataclass(frozen=True)
class HardFrame:
    image: np.ndarray
    probability: float
    label: int
    episode: int
    step: int
    angles: tuple[float, ...]


class KerasScorer:
    """Success probability of one raw camera frame under a trained classifier (``model.keras``)."""

    def __init__(self, model_path: Path, size: tuple[int, int]) -> None:
        self.model, self.size = load_keras(Path(model_path)), size

    def __call__(self, image: np.ndarray) -> float:
        return float(success_probability(predict_logits(self.model, preprocess(image, self.size)[None]))[0])


def search_episode(scene: GrabLiftScene, score: Scorer, mining: MiningConfig,
                   rng: np.random.Generator, episode: int) -> Iterator[HardFrame]:
    """One search episode of ``mining.steps`` reach actions; yield every frame scored >= ``min_probability``."""
    scene.reset(rng)
    best_command, best_probability = None, -1.0
    for step in range(mining.steps):
        if best_command is not None and rng.random() < mining.exploit:
            command = np.clip(best_command + rng.normal(0.0, mining.sigma, 4), -1.0, 1.0)
        else:
            command = rng.uniform(-1.0, 1.0, 4)
        scene.reach(scene.arm.command_to_angles(command))
        image = scene.render()
        probability = score(image)
        if probability > best_probability:
            best_command, best_probability = command, probability
        if probability >= mining.min_probability:
            yield HardFrame(image, probability, int(scene.is_success()), episode, step,
                            tuple(round(float(a), 6) for a in scene.arm.angles()))


def search(params: Params, score: Scorer, episodes: Iterable[int], stream: int) -> Iterator[HardFrame]:
    """The hard frames of the given search episodes (episode ``e`` seeded ``[seed, stream, e]``)."""
    scene = GrabLiftScene(params.scene, params.camera, params.arm, params.grasp)
    try:
        for episode in episodes:
            yield from search_episode(scene, score, params.mining, np.random.default_rng([params.seed, stream, episode]),
                                      episode)
    finally:
        scene.close()


def mine_shard(params: Params, model_path: Path, shard: int, out_dir: Path) -> dict:
    """Mine episodes ``shard, shard + workers, ...`` into ``out_dir`` (a capture-like session folder,
    created here); return its counts. The frames do not depend on how many workers share the episodes."""
    mining, out_dir = params.mining, Path(out_dir)
    for label in LABELS.values():
        (out_dir / label).mkdir(parents=True)
    score = KerasScorer(model_path, (params.classifier.width, params.classifier.height))
    records = []
    for frame in search(params, score, range(shard, mining.episodes, mining.workers), MINING_STREAM):
        name = f"{LABELS[frame.label]}/{frame.episode:05d}-{frame.step:03d}.png"
        atomic_write_bytes(out_dir / name, png_bytes(frame.image))
        records.append({"file": name, "label": frame.label, "kind": "mined", "episode": frame.episode,
                        "step": frame.step, "round1_probability": round(frame.probability, 6),
                        "joint_angles": dict(zip(ARM_JOINTS, frame.angles))})
    index = "".join(json.dumps(record, sort_keys=True) + "\n" for record in records)
    atomic_write_bytes(out_dir / INDEX_NAME, index.encode())
    return {"shard": shard, "frames_kept": len(records),
            "negative": sum(r["label"] == 0 for r in records), "positive": sum(r["label"] == 1 for r in records),
            "false_positives": sum(r["label"] == 0 and r["round1_probability"] >= 0.5 for r in records)}


def audit(params: Params, model_path: Path, episodes: int) -> dict:
    """How often the search fools a classifier: over ``episodes`` fresh search episodes against it,
    the frames it scores >= 0.5 with no cube lifted (false positives) and with one (true positives)."""
    score = KerasScorer(model_path, (params.classifier.width, params.classifier.height))
    frames = list(search(params, score, range(episodes), AUDIT_STREAM))
    scored = episodes * params.mining.steps
    false_positives = sum(f.label == 0 and f.probability >= 0.5 for f in frames)
    return {"episodes": episodes, "frames_scored": scored, "false_positives": false_positives,
            "false_positive_rate": round(false_positives / scored, 6) if scored else 0.0,
            "true_positives": sum(f.label == 1 and f.probability >= 0.5 for f in frames),
            "episodes_fooled": len({f.episode for f in frames if f.label == 0 and f.probability >= 0.5})}
