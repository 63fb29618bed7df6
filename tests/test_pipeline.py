"""The CI reproducibility checks: the smoke pipeline through DVC in a temporary copy of the repository.

One smoke `dvc repro` is shared by every check, here and in tests/test_pipeline_faults.py
(``pipeline_helpers.reproduced_smoke_copy``). The checks that only read work on this module's copy of it (the
``repo`` fixture); each check that edits params or re-runs stages gets a copy of its own (``own_repo``), so
the checks can run in any order or alone: full repro, no-op repro, metrics, outputs, targeted re-runs after
param changes, bad input, and a rebuild from scratch. The faults (interrupts, partial writes, damaged files) are in
tests/test_pipeline_faults.py, so that the two halves run on two pytest-xdist workers. Each check's time is
printed by pytest's ``--durations`` (the README test command passes it).
"""

from __future__ import annotations

import csv
import json
import math
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from conftest import ROOT
from pipeline_helpers import (CELL, CELL_ARGS, dvc, edit_params, files, ran, run, run_cache_entries, snapshot,
                              stage_names, tree_hashes, up_to_date)


def test_repro_runs_every_stage_and_leaves_a_clean_status(repo):
    root = repo["root"]
    assert ran(repo["first"]) == stage_names(root)
    assert "up to date" in dvc(root, "status", "dvc.yaml").stdout


def test_second_repro_runs_no_stage(repo):
    assert ran(dvc(repo["root"], "repro")) == set()


def test_metrics_show_is_a_small_headline_table_with_finite_values(repo):
    """Plain `dvc metrics show`: one row per (algorithm, representation) plus the reward model, <= 15 columns."""
    root = repo["root"]
    params = yaml.safe_load((root / "params.yaml").read_text())
    cells = [f"{a}-{r}" for a in params["policy"]["algorithms"] for r in params["policy"]["representations"]]
    shown = json.loads(dvc(root, "metrics", "show", "--json").stdout)
    entries = {name: entry for workspace in shown.values() for name, entry in workspace["data"].items()}
    assert set(entries) == {f"metrics/headline/{c}.json" for c in cells} | {"metrics/headline_reward_model.json"}
    columns = set()
    for name, entry in entries.items():
        assert "error" not in entry, (name, entry)
        for key, value in entry["data"].items():
            assert value is None or (isinstance(value, (int, float)) and math.isfinite(value)), (name, key, value)
            columns.add(key)
    assert len(columns) + 1 <= 15, sorted(columns)  # + the Path column
    table = dvc(root, "metrics", "show").stdout.splitlines()
    assert len(table) == len(entries) + 1 and len(table[0].split()) == len(columns) + 1


def test_results_have_the_full_schema_and_the_report_every_cell(repo):
    from pepperlift.core.host import TIMING_DIR, cpu
    from pepperlift.reporting.report import FIGURES, PAPER_LABELS

    root = repo["root"]
    params = yaml.safe_load((root / "params.yaml").read_text())
    results = json.loads((root / "metrics" / "results.json").read_text())
    report = (root / "reports" / "results.md").read_text()
    for rep in params["policy"]["representations"]:
        assert f"| {PAPER_LABELS[rep]} |" in report
        for algo in params["policy"]["algorithms"]:
            cell = results["cells"][f"{algo}-{rep}"]
            for figure in FIGURES:
                assert set(cell[figure]) == {"mean", "std", "min", "max"} and figure in cell["best"]
            assert cell["paper"] is not None and cell["paper_protocol"] is False and cell["deviations"]
    for algo in params["policy"]["algorithms"]:
        assert f"{algo.upper()} avg. task success %" in report
        assert f"{algo.upper()} GT, all seeds: full / cloning only / paper protocol" in report
    # The paper-protocol control (stage paper_protocol). The smoke grid itself trains with its setting
    # (sb3_defaults), so the control is the very same training (setting, budget, seed) and scores exactly as the
    # cell does on the same test episodes; the cells without one have none.
    control = params["policy"]["paper_protocol"]
    assert control["setting"] == params["policy"]["setting"] == "sb3_defaults" and control["representations"]
    for algo in params["policy"]["algorithms"]:
        for rep in params["policy"]["representations"]:
            controls = results["cells"][f"{algo}-{rep}"]["controls"]
            if rep not in control["representations"]:
                assert "paper_protocol" not in controls
                continue
            assert controls["paper_protocol"]["setting"] == "sb3_defaults"
            assert {k: v for k, v in controls["paper_protocol"].items() if k not in ("setting", "train_timesteps")} \
                == controls["full"]
            for seed in control["seeds"]:
                record = json.loads((root / "metrics" / "eval" / "paper_protocol" / f"{algo}-{rep}-s{seed}.json").read_text())
                cell = json.loads((root / "metrics" / "eval" / f"{algo}-{rep}-s{seed}.json").read_text())
                assert {k: record[k] for k in FIGURES} == {k: cell[k] for k in FIGURES}
                assert (root / "reports" / "eval" / "paper_protocol" / f"{algo}-{rep}-s{seed}.csv").read_bytes() == \
                    (root / "reports" / "eval" / f"{algo}-{rep}-s{seed}.csv").read_bytes()
    assert "†" in report  # smoke cells are all off the paper protocol, and marked
    # the smoke setting has incremental actions, for which there is no scripted grasp: the control says so
    scripted = json.loads((root / "metrics" / "scripted.json").read_text())
    assert scripted["clean"] is None and "action_mode" in scripted["reason"]
    assert "Scripted demonstrator: none for this profile" in report
    # Where the figures were computed (the kernels differ by CPU) is in each stage's timing file, not in results.
    timing = [root / out for out in lock_outs(root) if out.startswith(f"{TIMING_DIR}/")]
    assert "host" not in results and len(timing) >= len(stage_names(root)) - 8  # all but films, curves, report
    assert all(json.loads(path.read_text())["host"] == cpu() for path in timing)
    for name in ("training_curves.png", "test_curves.png", "success_by_representation.png"):
        assert (root / "reports" / "results" / name).stat().st_size > 1000
    film_stages = {s for s in stage_names(root) if s.startswith("film_policy")}
    assert film_stages == {f"film_policy@{a}-{r}-{s}" for a in params["policy"]["algorithms"]
                           for r in params["evaluation"]["filmstrip_representations"] for s in params["policy"]["seeds"]}
    lock = yaml.safe_load((root / "dvc.lock").read_text())["stages"]
    for stage in film_stages:
        folder = root / lock[stage]["outs"][0]["path"]
        filmed = json.loads((folder / "episodes.json").read_text())
        with open(root / "reports" / "eval" / f"{filmed['cell']}.csv", newline="") as handle:
            rows = list(csv.DictReader(handle))
        outcomes = {o for o in ("success", "failure") if o in filmed}
        assert outcomes, filmed  # every test episode is one or the other
        for outcome in ("success", "failure"):
            assert (folder / f"{outcome}.png").is_file() == (outcome in outcomes)
            if outcome in outcomes:  # the replay is the evaluation's episode: same outcome, same length
                row = next(r for r in rows if int(r["seed"]) == filmed[outcome]["episode_seed"])
                assert filmed[outcome]["gt_success"] == (outcome == "success") == (row["gt_success"] == "1")
                assert filmed[outcome]["length"] == int(row["length"])
    for rep in params["evaluation"]["filmstrip_representations"]:  # the report names the best cell's strips
        named = results["filmstrips"][rep]
        assert named["folder"] == f"reports/filmstrips/{named['cell']}" and named["cell"] in report
        for outcome in ("success", "failure"):
            assert (outcome in named) == (root / named["folder"] / f"{outcome}.png").is_file()


def test_every_trained_policy_loads_and_acts(repo):
    from pepperlift.rl.env import EnvSettings
    from pepperlift.config.params import parse_params
    from pepperlift.rl.storage import load_policy
    from pepperlift.rl.training import build_env

    root = repo["root"]
    params = parse_params(yaml.safe_load((root / "params.yaml").read_text()))
    settings = EnvSettings.from_params(params, root / "models" / "reward")
    for folder in sorted((root / "models" / "policies").iterdir()):
        model, manifest = load_policy(folder)
        env = build_env(settings, manifest["representation"], root / "models" / "representations" /
                        manifest["representation"])
        try:
            observation, _ = env.reset(seed=0)
            action, _ = model.predict(observation, deterministic=True)
            assert env.action_space.contains(np.asarray(action, np.float32)), folder.name
            env.step(action)
        finally:
            env.close()


def test_an_evaluation_param_reruns_only_those_evaluations_and_the_report(own_repo):
    """A representation's own test-episode count re-runs its evaluation cells and the report, and the scripted
    control (it plays the largest count), nothing else."""
    root = own_repo
    edit_params(root, "evaluation.min_episodes.pca50", 2)
    reran = ran(dvc(root, "repro"))
    expected = ({s for s in stage_names(root) if s.startswith("evaluate_policy@") and "-pca50-" in s}
                | {"evaluate_scripted", "report"})
    assert reran == expected and len(expected) == 4


def test_a_pca_param_reruns_the_representations_and_leaves_only_the_pca_cells_stale(own_repo):
    """Every representation stage reads ``representations``; only pca50's folder comes out different, so DVC
    then holds exactly the pca50 cells stale, on that folder alone. (Their re-run, what `dvc repro` does with
    a stale cell, is the evaluation-param check's; training them here would add a minute, not a check.)"""
    root = own_repo
    names = stage_names(root)
    prepare = sorted(s for s in names if s.startswith("prepare_representation@"))
    edit_params(root, "representations.pca.width", 80)
    edit_params(root, "representations.pca.height", 60)
    assert ran(dvc(root, "repro", "--single-item", *prepare)) == set(prepare)
    stale = json.loads(dvc(root, "status", "--json", "dvc.yaml").stdout)
    cells = {s for s in names if s.startswith(("train_policy@", "evaluate_policy@")) and "-pca50-" in s}
    assert set(stale) == cells and len(cells) == 4, stale
    assert all(changes == [{"changed deps": {"models/representations/pca50": "modified"}}]
               for changes in stale.values()), stale


def test_a_reward_export_param_reruns_only_the_export(own_repo):
    root = own_repo
    edit_params(root, "reward.latency_repeats", 7)
    assert ran(dvc(root, "repro")) == {"export_reward"}  # the re-export is byte-identical
    assert up_to_date(root)


BAD_PARAMS = [
    ("policy.n_envs", "2", "policy.n_envs", ["stages/train_policy.py", *CELL_ARGS]),                   # wrong type
    ("evaluation.timesteps", 0, "evaluation.timesteps", ["stages/evaluate_policy.py", *CELL_ARGS]),    # zero
    ("capture.sessions", -3, "capture.sessions", ["stages/capture.py"]),                                # negative
    ("policy.algorithms", ["ddpg", "ppo"], "policy.algorithms", ["stages/report.py"]),                  # unknown
    ("policy.demonstrations.per_representation", {"pixels_1x1": {"episodes": 2}},                    # unknown
     "policy.demonstrations: per_representation: unknown representation", ["stages/train_policy.py", *CELL_ARGS]),
    ("ablation.representation", "pca51", "ablation.representation: unknown representation",          # unknown
     ["stages/ablation_cell.py", "--setting", "sb3_defaults", "--algo", "ddpg", "--seed", "0"]),
    ("policy.hyperparameters", {"learning_rate": "1e-3"}, "policy.hyperparameters",                    # YAML 1.1
     ["stages/train_policy.py", *CELL_ARGS]),
    ("evaluation.timestep", 30, "evaluation.timestep", ["stages/evaluate_policy.py", *CELL_ARGS]),     # typo key
    ("env", KeyError, "env", ["stages/train_policy.py", *CELL_ARGS]),                                  # missing
]


@pytest.mark.parametrize("path, value, key, command", BAD_PARAMS, ids=[case[0] for case in BAD_PARAMS])
def test_bad_params_fail_naming_the_key_before_any_side_effect(repo, path, value, key, command):
    root = repo["root"]
    original = (root / "params.yaml").read_text()
    before = snapshot(root)
    try:
        edit_params(root, path, value)
        result = run(root, sys.executable, *command, check=False, timeout=300)
    finally:
        (root / "params.yaml").write_text(original)
    assert result.returncode == 2, result.stderr[-2000:]
    assert f"params.yaml: {key}" in result.stderr
    assert snapshot(root) == before


def test_a_revalidation_of_a_setting_it_does_not_name_fails_before_any_side_effect(repo):
    root = repo["root"]
    before = snapshot(root)
    result = run(root, sys.executable, "stages/ablation_revalidate.py", "--setting", "sb3_defaults", "--algo", "ddpg",
                 "--seed", "0", check=False, timeout=300)
    assert result.returncode == 2, result.stderr[-2000:]
    assert "ablation/revalidation.yaml: revalidation.settings" in result.stderr and "'sb3_defaults'" in result.stderr
    assert snapshot(root) == before


def test_bad_params_through_dvc_change_no_lock_and_no_run_cache(own_repo):
    root = own_repo
    lock = (root / "dvc.lock").read_bytes()
    runs, before = run_cache_entries(root), files(root)
    edit_params(root, "policy.n_envs", "two")
    result = dvc(root, "repro", check=False)
    # DVC itself cleared the failing stages' outputs (they are in its cache), but the stage wrote nothing
    # new and changed no file, the lock or the run cache.
    after = files(root)
    assert result.returncode != 0 and "params.yaml: policy.n_envs" in result.stdout + result.stderr
    assert (root / "dvc.lock").read_bytes() == lock and run_cache_entries(root) == runs
    assert set(after) <= set(before) and all(before[name] == digest for name, digest in after.items())


def test_a_cell_trained_from_demonstrations_is_scored_beside_its_cloned_model(own_repo):
    """With a lever setting that learns from demonstrations (the default profile's), a cell saves its model as it
    was right after them, before any RL step, beside the trained one, and its evaluation scores both on the
    same test episodes: the cloning-only control of the report's controls."""
    from pepperlift.rl.storage import CLONED_FILE

    root = own_repo
    edit_params(root, "policy.setting", yaml.safe_load((ROOT / "params.yaml").read_text())["policy"]["setting"])
    # The smoke reward model ends no scripted grasp (its few images teach it little): with a threshold this low
    # every episode ends on predicted success at once, and the plumbing is what is checked here.
    edit_params(root, "env.success_threshold", 1e-12)
    run(root, sys.executable, "stages/train_policy.py", *CELL_ARGS, timeout=900)
    run(root, sys.executable, "stages/evaluate_policy.py", *CELL_ARGS, timeout=900)
    manifest = json.loads((root / "models" / "policies" / CELL / "manifest.json").read_text())
    assert CLONED_FILE in manifest["files"]
    summary = json.loads((root / "metrics" / "eval" / f"{CELL}.json").read_text())
    assert summary["bc_only"]["episodes"] == summary["episodes"] >= 2
    assert 0 <= summary["bc_only"]["gt_success_rate"] <= 1 and "bc_only" not in summary["bc_only"]
    _assert_paired(summary, summary["bc_only"])


def _assert_paired(policy: dict, control: dict) -> None:
    """The paired record of a control played on the policy's own episodes adds up to both success rates."""
    paired, episodes = control["paired"], policy["episodes"]
    assert sum(paired[key] for key in ("policy_only", "control_only", "both", "neither")) == episodes
    assert paired["policy_only"] + paired["both"] == round(policy["gt_success_rate"] * episodes)
    assert paired["control_only"] + paired["both"] == round(control["gt_success_rate"] * episodes)
    assert 0 < paired["mcnemar_p"] <= 1


def test_the_lever_study_trains_validates_revalidates_and_chooses_on_validation(own_repo):
    """`dvc repro ablation/dvc.yaml` from scratch on the smoke run, two settings x one algorithm x one seed: each
    cell trains at the study's budget and plays the validation episodes (never the test ones), the revalidation
    plays more of them whose first ones are the cell's own, and the report chooses among the settings it ran."""
    root = own_repo
    (root / "ablation" / "dvc.lock").unlink(missing_ok=True)  # the default profile's study, as a user starts anew
    for path, value in (("ablation.run", ["sb3_defaults", "noise"]), ("ablation.algorithms", ["ddpg"]),
                        ("ablation.seeds", [0]), ("ablation.timesteps", 80), ("ablation.validation_episodes", 2)):
        edit_params(root, path, value)
    (root / "ablation" / "revalidation.yaml").write_text(yaml.safe_dump({"revalidation": {"episodes": 3,
                                                                                          "settings": ["noise"]}}))
    result = dvc(root, "repro", "ablation/dvc.yaml", timeout=1800)
    assert ran(result) == {f"ablation/dvc.yaml:{stage}" for stage in (
        "ablation_cell@sb3_defaults-ddpg-0", "ablation_cell@noise-ddpg-0", "ablation_revalidate@noise-ddpg-0",
        "ablation_report")}
    params = yaml.safe_load((root / "params.yaml").read_text())
    cells = {s: json.loads((root / "metrics" / "ablation" / f"{s}-ddpg-rewards15-s0.json").read_text())
             for s in ("sb3_defaults", "noise")}
    for setting, cell in cells.items():
        assert cell["timesteps"] == 80 and cell["overrides"] == params["ablation"]["settings"][setting]
        validation = cell["validation"]
        assert validation["seed"] == params["ablation"]["validation_seed"] != params["evaluation"]["seed"]
        assert validation["episodes"] == 2 and 0 <= validation["gt_success_rate"] <= 1
        assert (root / "models" / "ablation" / f"{setting}-ddpg-rewards15-s0" / "manifest.json").exists()
    assert any("action_noise_sigma=0.3" in note for note in cells["noise"]["deviations"])
    assert not any("action_noise_sigma" in note for note in cells["sb3_defaults"]["deviations"])
    again = json.loads((root / "metrics" / "ablation_revalidation" / "noise-ddpg-rewards15-s0.json").read_text())
    assert again["validation"]["episodes"] == 3 and again["matches_cell_validation"] is True
    study = json.loads((root / "metrics" / "ablation.json").read_text())
    assert study["chosen"] in ("sb3_defaults", "noise") and study["timesteps"] == 80 and study["missing"] == []
    assert set(study["rows"]) == {"sb3_defaults-ddpg", "noise-ddpg"}
    assert all(row["current_reward_model"] for row in study["rows"].values())
    assert study["rows"]["noise-ddpg"]["validation_episodes"] == [3]  # the revalidation's, in place of the cell's 2
    assert study["rows"]["sb3_defaults-ddpg"]["validation_episodes"] == [2]
    assert study["chosen"] in (root / "reports" / "ablation.md").read_text()
    assert "up to date" in dvc(root, "status", "ablation/dvc.yaml").stdout


def test_the_spread_study_trains_tests_scores_its_controls_and_reports_every_spread(own_repo):
    """`dvc repro spread/dvc.yaml` on the smoke run with the default profile's spread setting (demonstrations, the
    demonstrator aiming at the cube), two spreads x one cell: each cell trains at the study's budget with the cube
    spread sideways, plays the test episodes with its trained and its cloned actor, the scripted demonstrator plays
    them open loop and aimed, and the report holds every spread with its controls."""
    root = own_repo
    edit_params(root, "spread.setting", yaml.safe_load((ROOT / "params.yaml").read_text())["spread"]["setting"])
    edit_params(root, "env.success_threshold", 1e-12)  # the smoke reward model ends no grasp: every step ends one
    result = dvc(root, "repro", "spread/dvc.yaml", timeout=1800)
    assert ran(result) == {f"spread/dvc.yaml:{stage}" for stage in (
        "spread_cell@0.01-ddpg-rewards15-0", "spread_cell@0.03-ddpg-rewards15-0", "spread_scripted@0.01",
        "spread_scripted@0.03", "spread_report")}
    params = yaml.safe_load((root / "params.yaml").read_text())
    for spread in ("0.01", "0.03"):
        cell = json.loads((root / "metrics" / "spread" / f"{spread}-ddpg-rewards15-s0.json").read_text())
        assert cell["spread"] == float(spread) and cell["track_cube"] is True and cell["train_timesteps"] == 80
        assert cell["episodes"] == cell["bc_only"]["episodes"] == params["spread"]["episodes"]
        _assert_paired(cell, cell["bc_only"])
        assert cell["validation"]["episodes"] == params["spread"]["validation_episodes"]
        assert cell["validation"]["seed"] == params["ablation"]["validation_seed"]  # never the test seeds
        assert any("teleoperator" in note for note in cell["deviations"])
        scripted = json.loads((root / "metrics" / "spread_scripted" / f"{spread}.json").read_text())
        assert {v: scripted[v]["episodes"] for v in ("open_loop", "tracked", "tracked_noisy")} == \
            dict.fromkeys(("open_loop", "tracked", "tracked_noisy"), params["spread"]["episodes"])
        assert (root / "models" / "spread" / f"{spread}-ddpg-rewards15-s0" / "cloned.zip").exists()
    study = json.loads((root / "metrics" / "spread.json").read_text())
    assert set(study) == {"0.01", "0.03"} and all(set(rows) == {"ddpg-rewards15"} for rows in study.values())
    row = study["0.03"]["ddpg-rewards15"]
    assert row["episodes"] == params["spread"]["episodes"] and row["seeds"] == 1 and row["seed_list"] == [0]
    assert set(row["controls"]) == {"bc_only", "scripted_open_loop", "scripted_tracked", "scripted_tracked_noisy"}
    assert row["validation"]["episodes"] == params["spread"]["validation_episodes"]
    assert "Spread ±3 cm" in (root / "reports" / "spread.md").read_text()
    assert (root / "reports" / "spread" / "gt_success_by_spread.png").read_bytes().startswith(b"\x89PNG")
    assert "up to date" in dvc(root, "status", "spread/dvc.yaml").stdout


def lock_outs(root: Path) -> dict[str, str]:
    """path -> md5 of every output dvc.lock records."""
    stages = yaml.safe_load((root / "dvc.lock").read_text())["stages"]
    return {out["path"]: out["md5"] for entry in stages.values() for out in entry.get("outs", [])}


def test_a_forced_rerun_writes_the_same_bytes_except_the_timing_files(own_repo):
    """`dvc repro --force` on a copy of the smoke run re-runs every stage, and dvc.lock records the first run's
    md5 for every output (models, archives, images, JSON) but the timing files (pepperlift.core.host.TIMING_DIR)."""
    from pepperlift.core.host import TIMING_DIR

    root = own_repo
    before = lock_outs(root)
    assert ran(dvc(root, "repro", "--force")) == stage_names(root)
    after = lock_outs(root)
    assert set(after) == set(before)
    timing = {path for path in before if path.startswith(f"{TIMING_DIR}/")}
    assert len(timing) >= 10  # capture, classifiers, mining, export, every cell's training and evaluation
    assert {path for path in before if before[path] != after[path]} - timing == set()


def test_rebuild_from_scratch_restores_identical_images(repo, tmp_path):
    """A copy without data, lock or DVC cache captures the very same images (the shared copy is left as it is)."""
    root = repo["root"]
    images = tree_hashes(root / "data" / "capture")
    scratch = tmp_path / "scratch"
    shutil.copytree(root, scratch, symlinks=True, ignore=lambda folder, names: [
        n for n in names if (Path(folder) == root and n in ("data", "models", "dvc.lock"))
        or (Path(folder) == root / ".dvc" and n in ("cache", "tmp"))])
    result = dvc(scratch, "repro", "capture")
    assert "capture" in ran(result)
    assert tree_hashes(scratch / "data" / "capture") == images
