"""PCA of camera images (the ``pca50`` state representation).

Fitted with scikit-learn on the training sessions' images only; stored as a plain ``.npz``
(mean and components, no pickle) with a sha256 manifest, and applied with NumPy.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pepperlift.core.artifacts import read_manifest, verified_file
from pepperlift.core.dataset import preprocess

PCA_FILE = "pca.npz"


def _flatten(images: np.ndarray) -> np.ndarray:
    return images.reshape(len(images), -1).astype(np.float32) / 255.0


def fit_pca(images: np.ndarray, components: int, seed: int) -> dict[str, np.ndarray]:
    """Mean, components and explained variance ratio of uint8 images (n, h, w, 3)."""
    from sklearn.decomposition import PCA

    if len(images) <= components:
        raise ValueError(f"PCA with {components} components needs more than {components} images, got {len(images)}")
    pca = PCA(n_components=components, svd_solver="randomized", random_state=seed)
    pca.fit(_flatten(images))
    return {"mean": pca.mean_.astype(np.float32), "components": pca.components_.astype(np.float32),
            "explained_variance_ratio": pca.explained_variance_ratio_.astype(np.float64)}


def save_pca(fit: dict[str, np.ndarray], size: tuple[int, int], folder: Path) -> dict:
    """Write ``pca.npz`` into ``folder`` (a staging folder); return the manifest entries."""
    with open(Path(folder) / PCA_FILE, "wb") as handle:
        np.savez(handle, **fit)
    return {"width": size[0], "height": size[1], "components": int(len(fit["components"])),
            "explained_variance": float(fit["explained_variance_ratio"].sum())}


class PCAProjection:
    """Projects RGB frames onto a verified PCA fit."""

    def __init__(self, folder: Path) -> None:
        manifest = read_manifest(folder)
        with np.load(verified_file(folder, PCA_FILE), allow_pickle=False) as data:
            self.mean = data["mean"]
            self.components = data["components"]
        self.size = (int(manifest["pca"]["width"]), int(manifest["pca"]["height"]))
        self.dim = len(self.components)

    def __call__(self, frame: np.ndarray) -> np.ndarray:
        image = preprocess(frame, self.size)
        return ((_flatten(image[None])[0] - self.mean) @ self.components.T).astype(np.float32)
