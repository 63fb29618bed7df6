"""The captured dataset as the ML side reads it: a leaf module (no simulator, no TensorFlow).

A capture session is a folder ``session_NN/`` with ``index.jsonl`` (one JSON record per image:
file, label, ...) and the PNGs under ``success/`` and ``failure/``; mined frames use the same layout.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image

#: Label -> the folder of its images.
LABELS = {0: "failure", 1: "success"}
INDEX_NAME = "index.jsonl"


def read_index(session_dir: Path) -> list[dict]:
    """The records of a captured session's index."""
    with open(Path(session_dir) / INDEX_NAME) as handle:
        return [json.loads(line) for line in handle]


class DatasetError(ValueError):
    """Captured images are missing, truncated or of the wrong size; the message lists them."""


@dataclass(frozen=True)
class Split:
    images: np.ndarray  # uint8 (n, height, width, 3), already preprocessed
    labels: np.ndarray  # int64 (n,)
    files: tuple[str, ...]


def preprocess(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Resize an RGB uint8 frame to ``size`` = (width, height) with PIL's bilinear filter."""
    if image.shape[1] == size[0] and image.shape[0] == size[1]:
        return image
    return np.asarray(Image.fromarray(image).resize(size, Image.Resampling.BILINEAR))


def load_split(capture_dir: Path, sessions, source_size: tuple[int, int], size: tuple[int, int]) -> Split:
    """Load and check every image of ``sessions``; raise DatasetError listing all bad files."""
    images, labels, files, bad = [], [], [], []
    for session in sessions:
        folder = Path(capture_dir) / f"session_{session:02d}"
        try:
            records = read_index(folder)
        except (OSError, ValueError) as error:
            raise DatasetError(f"cannot read the index of {folder}: {error}") from None
        for record in records:
            path = folder / record["file"]
            try:
                with Image.open(path) as handle:
                    handle.load()  # decodes fully: a truncated PNG fails here
                    if handle.size != source_size or handle.mode != "RGB":
                        raise ValueError(f"is {handle.size[0]}x{handle.size[1]} {handle.mode}, "
                                         f"expected {source_size[0]}x{source_size[1]} RGB")
                    pixels = np.asarray(handle)
            except (OSError, ValueError, SyntaxError) as error:
                bad.append(f"{path}: {error}")
                continue
            images.append(preprocess(pixels, size))
            labels.append(int(record["label"]))
            files.append(str(path))
    if bad:
        listing = "\n  ".join(bad[:50]) + (f"\n  ... and {len(bad) - 50} more" if len(bad) > 50 else "")
        raise DatasetError(f"{len(bad)} bad image(s):\n  {listing}")
    if not images:
        raise DatasetError(f"no images in sessions {list(sessions)} of {capture_dir}")
    return Split(np.stack(images), np.asarray(labels, dtype=np.int64), tuple(files))
