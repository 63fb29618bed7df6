"""Stage prepare_representation (a DVC matrix cell): build models/representations/<name>/.

pca50 fits its PCA on the classifier's training sessions only; embeddings exports the
ImageNet encoder to ONNX; the other representations need no resource and get a folder with
only a manifest, so each training cell depends on exactly its own representation.
"""

from __future__ import annotations

import argparse

from common import ROOT, exit_cleanly_on_sigterm, fail, load_params
from pepperlift.core.artifacts import ArtifactError
from pepperlift.core.dataset import DatasetError
from pepperlift.rl.representations import PrepareInputs, get, prepare


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--name", required=True, help="a representation listed in policy.representations")
    args = parser.parse_args()
    params = load_params()
    if args.name not in params.policy.representations:
        fail(f"--name {args.name!r} is not in policy.representations {list(params.policy.representations)}")
    try:
        get(args.name)  # the registry's own lookup names the representations it knows
    except ValueError as error:
        fail(f"params.yaml: policy.representations: {error}")
    exit_cleanly_on_sigterm()
    inputs = PrepareInputs(ROOT / "data" / "capture", params.classifier.train_sessions,
                           (params.camera.width, params.camera.height), params.representations.pca,
                           params.representations.embedding, params.seed)
    try:
        manifest = prepare(args.name, inputs, ROOT / "models" / "representations" / args.name)
    except (DatasetError, ArtifactError) as error:
        fail(error)
    print(f"{args.name}: {sorted(manifest['files']) or 'no resource files'}")


if __name__ == "__main__":
    main()
