"""The results table's arithmetic: mean/std over seeds, the best run, the paper's figures (exact values)."""

from __future__ import annotations

import pytest

import numpy as np

from pepperlift.reporting.report import (PAPER_LABELS, aggregate, best_run, film_seeds, filmstrip, table_markdown,
                                         training_curve)
from pepperlift.core.stats import wilson_interval


def _evaluation(seed: int, gt: float, task: float, reward: float, representation: str = "rewards15") -> dict:
    return {"cell": f"td3-{representation}-s{seed}", "algorithm": "td3", "representation": representation,
            "seed": seed, "train_timesteps": 10000, "paper_protocol": False, "deviations": [f"note {seed % 2}"],
            "episodes": 100, "avg_reward": reward, "avg_task_success_pct": task, "gt_success_rate": gt,
            "predicted_success_rate": gt - 0.1, "disagreement_rate": 0.1, "mean_episode_length": 10.0 + seed,
            "gt_success_ci95": [gt - 0.05, gt + 0.05]}


def test_aggregate_gives_mean_std_over_seeds_the_best_run_and_the_paper():
    runs = [_evaluation(2, 0.83, 77.0, 0.9), _evaluation(0, 0.88, 65.5, 0.87), _evaluation(1, 0.86, 82.0, 1.1)]
    cell = aggregate(runs, ["td3"], ["rewards15"])["td3-rewards15"]
    assert cell["seeds"] == [0, 1, 2] and cell["test_episodes"] == [100, 100, 100]
    assert cell["gt_success_rate"] == {"mean": pytest.approx(0.856667), "std": pytest.approx(0.020548),
                                       "min": 0.83, "max": 0.88}
    assert cell["mean_episode_length"]["mean"] == 11.0
    assert cell["best"]["seed"] == 0 and cell["best"]["gt_success_rate"] == 0.88  # GT first, not task success
    assert cell["best"]["gt_success_ci95"] == [pytest.approx(0.83), pytest.approx(0.93)]
    assert cell["paper"] == {"avg_reward": 2.326, "avg_task_success_pct": 96.78}
    assert cell["deviations"] == ["note 0", "note 1"] and cell["paper_protocol"] is False
    assert "0.880 [0.830, 0.930] (0.857 ± 0.021) †" in table_markdown(
        {"td3-rewards15": cell}, ["td3"], ["rewards15"])


def test_the_controls_pool_every_seeds_test_episodes_with_the_cloned_actors_on_the_same_ones():
    runs = [{**_evaluation(seed, gt, 80.0, 1.0), "bc_only": {"episodes": 100, "gt_success_rate": bc}}
            for seed, gt, bc in ((0, 0.96, 0.90), (1, 0.94, 0.97))]
    cell = aggregate(runs, ["td3"], ["rewards15"])["td3-rewards15"]
    full, cloned = cell["controls"]["full"], cell["controls"]["bc_only"]
    assert (full["gt_success_rate"], full["episodes"], full["seeds"]) == (0.95, 200, 2)  # 190 of 200
    assert (cloned["gt_success_rate"], cloned["episodes"]) == (0.935, 200)                # 187 of 200
    assert full["gt_success_ci95"] == [pytest.approx(v, abs=1e-6) for v in wilson_interval(190, 200)]
    assert "0.950 [0.910, 0.973] of 200 / 0.935 [0.892, 0.962] of 200" in table_markdown(
        {"td3-rewards15": cell}, ["td3"], ["rewards15"])
    plain = aggregate([_evaluation(0, 0.5, 50.0, 1.0)], ["td3"], ["rewards15"])["td3-rewards15"]
    assert set(plain["controls"]) == {"full"}  # no demonstrations, no cloning-only control
    assert "of 100 / –" in table_markdown({"td3-rewards15": plain}, ["td3"], ["rewards15"])


def test_rl_against_its_clone_is_paired_on_the_same_episodes_pooled_over_seeds_and_said_in_words():
    from pepperlift.reporting.controls import paired_text, rl_over_cloning_text
    from pepperlift.core.stats import paired_counts

    # seed 0: RL lifts 6 episodes its clone missed, loses 1; seed 1: RL lifts 3 more, loses none
    seed0 = paired_counts([True] * 6 + [False] + [True] * 90 + [False] * 3, [False] * 6 + [True] + [True] * 90
                          + [False] * 3)
    seed1 = paired_counts([True] * 3 + [True] * 97, [False] * 3 + [True] * 97)
    assert seed0 == {"policy_only": 6, "control_only": 1, "both": 90, "neither": 3, "mcnemar_p": 0.125}
    runs = [{**_evaluation(seed, gt, 80.0, 1.0), "bc_only": {"episodes": 100, "gt_success_rate": bc, "paired": pairs}}
            for seed, gt, bc, pairs in ((0, 0.96, 0.91, seed0), (1, 1.0, 0.97, seed1))]
    cell = aggregate(runs, ["td3"], ["rewards15"])["td3-rewards15"]
    paired = cell["controls"]["bc_only"]["paired"]
    assert paired == {"policy_only": 9, "control_only": 1, "both": 187, "neither": 3, "mcnemar_p": 0.021484}
    assert paired_text(paired) == "+9 / −1 episodes against the clone, McNemar p = 0.0215: RL better"
    assert paired_text({**paired, "policy_only": 1, "control_only": 9}).endswith(": RL worse than the clone")
    assert paired_text(seed0).endswith(": no difference shown")  # 6 to 1 is not enough at 5 %
    lines = rl_over_cloning_text({"td3-rewards15": cell}, ["td3"], ["rewards15"], PAPER_LABELS)
    assert lines[2] == ("- TD3 × Last 15 rewards: after RL 0.980 [0.950, 0.992] of 200, cloning only 0.940 "
                        "[0.898, 0.965] of 200; +9 / −1 episodes against the clone, McNemar p = 0.0215: RL better.")
    plain = aggregate([_evaluation(0, 0.5, 50.0, 1.0)], ["td3"], ["rewards15"])
    assert rl_over_cloning_text(plain, ["td3"], ["rewards15"], PAPER_LABELS) == []  # no demonstrations: nothing to compare
    unpaired = aggregate([{**runs[0], "bc_only": {"episodes": 100, "gt_success_rate": 0.91}}], ["td3"], ["rewards15"])
    assert "paired" not in unpaired["td3-rewards15"]["controls"]["bc_only"]  # an older record: intervals only


def test_the_scripted_control_joins_every_cell_and_the_report_says_so():
    from pepperlift.reporting.controls import scripted_text

    scripted = {"sigma": 0.03, "clean": {"gt_success_rate": 0.99, "gt_success_ci95": [0.95, 0.998], "episodes": 100,
                                         "avg_reward": 1.0},
                "noisy": {"gt_success_rate": 0.8, "gt_success_ci95": [0.71, 0.87], "episodes": 100}}
    cells = aggregate([_evaluation(0, 0.9, 80.0, 1.0), _evaluation(0, 0.5, 40.0, 0.5, "pca50")], ["td3"],
                      ["rewards15", "pca50"], scripted)
    for cell in cells.values():
        assert cell["controls"]["scripted"] == {"gt_success_rate": 0.99, "gt_success_ci95": [0.95, 0.998],
                                                "episodes": 100}
        assert cell["controls"]["scripted_noisy"]["gt_success_rate"] == 0.8
    assert "0.990 [0.950, 0.998] of 100 clean, 0.800 [0.710, 0.870] of 100" in scripted_text(scripted)
    none = {"clean": None, "noisy": None, "reason": "demonstrations need arm.action_mode reach or delta"}
    assert set(aggregate([_evaluation(0, 0.9, 80.0, 1.0)], ["td3"], ["rewards15"], none)["td3-rewards15"]
               ["controls"]) == {"full"}
    assert "none for this profile (demonstrations need" in scripted_text(none)


def test_best_run_breaks_ties_on_task_success_then_reward_then_the_lowest_seed():
    tied = [_evaluation(3, 0.5, 10.0, 1.0), _evaluation(1, 0.5, 10.0, 1.0), _evaluation(2, 0.5, 10.0, 0.9)]
    assert best_run(tied)["seed"] == 1
    assert best_run([*tied, _evaluation(4, 0.5, 11.0, 0.1)])["seed"] == 4


def test_aggregate_names_a_missing_cell():
    with pytest.raises(ValueError, match="no result for representation 'pca50' x td3"):
        aggregate([_evaluation(0, 0.5, 1.0, 1.0)], ["td3"], ["rewards15", "pca50"])


def test_film_seeds_are_the_first_success_and_the_first_failure_where_there_are_any():
    rows = [{"seed": "100000", "gt_success": "0"}, {"seed": "100001", "gt_success": "1"},
            {"seed": "100002", "gt_success": "1"}, {"seed": "100003", "gt_success": "0"}]
    assert film_seeds(rows) == {"success": 100001, "failure": 100000}
    assert film_seeds(rows[1:3]) == {"success": 100001}
    assert film_seeds([]) == {}


def test_training_curve_pairs_timesteps_with_episode_rewards_by_step(tmp_path):
    (tmp_path / "train").mkdir()
    (tmp_path / "timesteps.tsv").write_text("step\ttimesteps\n0\t50\n1\t63\n2\t113\n")
    (tmp_path / "train" / "episode_reward.tsv").write_text("step\tepisode_reward\n1\t0.25\n0\t1.5\n2\t0.000123\n")
    assert training_curve(tmp_path) == [(50, 1.5), (63, 0.25), (113, 0.000123)]
    (tmp_path / "train" / "episode_reward.tsv").write_text("step\tepisode_reward\n0\t1.5\n")
    with pytest.raises(ValueError, match="different episodes"):
        training_curve(tmp_path)


def test_filmstrip_has_one_tile_per_frame_in_rows_of_columns():
    frames = [np.full((24, 32, 3), 40 * i, np.uint8) for i in range(5)]  # the reset frame and four steps
    sheet = filmstrip(frames, [0.1, 0.2, 0.9, 0.99], [False, False, True, True], columns=3, seed=100004)
    small = filmstrip(frames[:2], [0.1], [False], columns=3, seed=100004)
    assert sheet.width == small.width == 3 * 32 and sheet.height == 2 * small.height  # 5 tiles: 2 rows of 3
    other_seed = filmstrip(frames, [0.1, 0.2, 0.9, 0.99], [False, False, True, True], columns=3, seed=7)
    assert np.asarray(other_seed).tolist() != np.asarray(sheet).tolist()  # the first caption names the seed


def test_the_spread_study_pools_each_cells_seeds_and_sets_the_scripted_controls_beside_them(tmp_path):
    from pepperlift.reporting.spread import aggregate, markdown, plot

    def summary(successes: int) -> dict:  # of 10 test episodes
        return {"gt_success_rate": successes / 10, "gt_success_ci95": [0.0, 1.0], "episodes": 10,
                "predicted_success_rate": successes / 10}

    def record(spread, seed, successes, cloned, validated=None):
        return {"spread": spread, "algorithm": "td3", "representation": "rewards15", "seed": seed,
                "train_timesteps": 10000, "track_cube": True, **summary(successes), "bc_only": summary(cloned),
                **({} if validated is None else {"validation": {"seed": 200000, **summary(validated)}})}

    scripted = {"0.05": {"open_loop": {"gt_success_rate": 0.5, "gt_success_ci95": [0.2, 0.8], "episodes": 10},
                         "tracked": {"gt_success_rate": 1.0, "gt_success_ci95": [0.7, 1.0], "episodes": 10},
                         "tracked_noisy": None}}
    study = aggregate([record(0.05, 1, 6, 9, 5), record(0.05, 0, 8, 9, 7), record(0.01, 0, 10, 10)], scripted)
    assert list(study) == ["0.01", "0.05"]
    row = study["0.05"]["td3-rewards15"]
    assert (row["gt_success_rate"], row["episodes"], row["seeds"], row["seed_list"]) == (0.7, 20, 2, [0, 1])
    assert row["predicted_success_rate"] == 0.7 and row["controls"]["bc_only"]["gt_success_rate"] == 0.9
    assert set(row["controls"]) == {"bc_only", "scripted_open_loop", "scripted_tracked"}  # no noisy record: none
    assert set(study["0.01"]["td3-rewards15"]["controls"]) == {"bc_only"}
    assert row["validation"]["gt_success_rate"] == 0.6 and row["validation"]["episodes"] == 20  # pooled, apart
    assert "validation" not in study["0.01"]["td3-rewards15"]  # its seed played none
    low, high = row["gt_success_ci95"]
    assert low < 0.7 < high
    text = markdown(study, {"setting": "s", "timesteps": 10000, "episodes": 10, "track_cube": True},
                    ["0.03-td3-rewards15-s0"])
    assert "## Spread ±5 cm" in text and "## Spread ±1 cm" in text and "0.700 [" in text and "0.600 [" in text
    assert "`0.03-td3-rewards15-s0`" in text
    plot(study, tmp_path / "spread.png")
    assert (tmp_path / "spread.png").read_bytes().startswith(b"\x89PNG")
