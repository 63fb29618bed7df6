"""Stage spread_report (spread/dvc.yaml): metrics/spread.json, reports/spread.md and the plot
reports/spread/gt_success_by_spread.png from every spread cell and scripted control that has run.

metrics/spread.json: ``{"<spread>": {"<algo>-<representation>": {"gt_success_rate", "gt_success_ci95", "episodes",
"seeds", "seed_list", "predicted_success_rate", "train_timesteps", "track_cube", "controls"}}}``
(:func:`pepperlift.reporting.spread.aggregate`); cells not run yet are listed in the report.
"""

from __future__ import annotations

import json

from common import ROOT, all_or_nothing, exit_cleanly_on_sigterm, fail, load_params
from pepperlift.core.io import atomic_write_bytes, write_json
from pepperlift.reporting.spread import aggregate, markdown, plot


def main() -> None:
    params = load_params()
    exit_cleanly_on_sigterm()
    study = params.spread
    labels = list(study.labels)
    names = [f"{s}-{a}-{r}-s{seed}" for s in labels for a in study.algorithms for r in study.representations
             for seed in study.seeds]
    paths = {name: ROOT / "metrics" / "spread" / f"{name}.json" for name in names}
    missing = [name for name, path in paths.items() if not path.exists()]
    try:
        records = [json.loads(path.read_text()) for name, path in paths.items() if name not in missing]
        scripted = {s: json.loads((ROOT / "metrics" / "spread_scripted" / f"{s}.json").read_text()) for s in labels
                    if (ROOT / "metrics" / "spread_scripted" / f"{s}.json").exists()}
    except (OSError, ValueError) as error:
        fail(f"cannot read a spread record: {error}")
    if not records:
        fail(f"no spread cell has run yet (metrics/spread/ has none of {names}); `dvc repro spread/dvc.yaml`")
    rows = aggregate(records, scripted)
    outputs = [ROOT / "metrics" / "spread.json", ROOT / "reports" / "spread.md",
               ROOT / "reports" / "spread" / "gt_success_by_spread.png"]
    text = markdown(rows, {"setting": params.spread.setting, "timesteps": study.timesteps,
                           "episodes": study.episodes, "track_cube": study.track_cube}, missing)
    with all_or_nothing([], outputs):
        write_json(outputs[0], rows)
        atomic_write_bytes(outputs[1], text.encode())
        plot(rows, outputs[2])
    print(text)


if __name__ == "__main__":
    main()
