"""The learning levers (reward temperature, success bootstrap, reach actions, noise), evaluation
with ground truth, and the ablation's aggregation."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from pepperlift.core.joints import ARM_JOINTS
from pepperlift.reporting.ablation import aggregate, dep_hash, markdown, out_hash, parse_revalidation, revalidated, revalidation_done, winner
from pepperlift.rl.env import EnvSettings, env_deviations, make
from pepperlift.core.stats import wilson_interval
from pepperlift.rl.evaluation import Episode, evaluate, summarize
from pepperlift.rl.probing import OpenLoopPolicy, traced_episode
from pepperlift.rl.representations import wrap
from pepperlift.reward.model import tempered_probability
from pepperlift.sim.scene import GrabLiftScene


def _settings(base: EnvSettings, arm: dict | None = None, env: dict | None = None) -> EnvSettings:
    return EnvSettings(base.scene, base.camera, base.arm.model_copy(update=arm or {}), base.grasp,
                       base.env.model_copy(update=env or {}), base.reward_model, base.reward_runtime)


def _grasp_angles(demo) -> list[list[float]]:
    """The scripted grasp as three reach actions: descend with the hand open, close, lift."""
    return [[demo.grasp_pitch, demo.elbow_roll, demo.open_hand, demo.shoulder_roll],
            [demo.grasp_pitch, demo.elbow_roll, demo.closed_hand, demo.shoulder_roll],
            [demo.lift_pitch, demo.elbow_roll, demo.closed_hand, demo.shoulder_roll]]


def test_temperature_softens_the_reward_but_not_the_success_decision(env_settings):
    env = make(_settings(env_settings, env={"reward_temperature": 3.0}))
    try:
        env.reset(seed=0)
        _, reward, _, _, info = env.step(np.zeros(4, np.float32))
        logits = env.unwrapped.reward_model.frame_logits(env.unwrapped.camera_frame(160, 120)[None])
        assert reward == info["reward"] == pytest.approx(float(tempered_probability(logits, 3.0)[0]), abs=1e-7)
        assert info["predicted_success"] == pytest.approx(float(tempered_probability(logits)[0]), abs=1e-7)
        assert info["ended_on_success"] == (info["predicted_success"] >= env_settings.env.success_threshold)
        # Tempering moves a probability towards 0.5 and keeps it on its side of 0.5.
        p, q = info["predicted_success"], reward
        assert (p < 0.5 and p < q < 0.5) or (p > 0.5 and 0.5 < q < p) or p == q == 0.5
    finally:
        env.close()
    np.testing.assert_array_equal(tempered_probability([[0.0, 3.0]], 3.0), tempered_probability([[0.0, 1.0]]))
    with pytest.raises(ValueError, match="temperature must be > 0"):
        tempered_probability([[0.0, 1.0]], 0.0)


@pytest.mark.parametrize("bootstrap", [False, True])
def test_predicted_success_ends_the_episode_as_terminal_or_truncated(env_settings, bootstrap):
    env = make(_settings(env_settings, env={"success_threshold": 1e-12, "success_bootstrap": bootstrap}))
    try:
        env.reset(seed=0)
        _, _, terminated, truncated, info = env.step(np.zeros(4, np.float32))
        assert info["ended_on_success"] is True
        assert (terminated, truncated) == (not bootstrap, bootstrap)
    finally:
        env.close()


def test_action_margin_widens_the_action_so_the_bounds_are_inside_tanh_reach(env_settings):
    from pepperlift.rl.env import widen_action

    action = np.array([0.95, -0.95, 0.5, 1.0 / 1.1], np.float32)
    assert widen_action(action, 0.0) is action  # off: the action itself, bit for bit
    np.testing.assert_allclose(widen_action(action, 0.1), [1.0, -1.0, 0.55, 1.0], rtol=1e-6)
    assert widen_action(action, 0.1).dtype == np.float32
    env = make(_settings(env_settings, arm={"action_mode": "reach"}, env={"action_margin": 0.1}))
    try:
        env.reset(seed=0)
        env.step(np.array([0.93, -0.92, 0.0, 0.5], np.float32))
        arm = env.unwrapped.scene.arm
        np.testing.assert_allclose(arm.targets, arm.command_to_angles([1.0, -1.0, 0.0, 0.55]), atol=1e-6)
        assert arm.targets[0] == arm.high[0] and arm.targets[1] == arm.low[1]  # on the bounds, not short of them
    finally:
        env.close()


def test_reach_actions_last_the_travel_time_and_three_of_them_grasp(smoke_params):
    arm = smoke_params.arm.model_copy(update={"action_mode": "reach"})
    with GrabLiftScene(smoke_params.scene, smoke_params.camera, arm, smoke_params.grasp) as scene:
        scene.reset(np.random.default_rng(2))
        first, *rest = _grasp_angles(smoke_params.demo)
        # Home pitch 0.3 -> 0.5 at 1 rad/s: 0.2 s = 48 physics steps at 240 Hz (the hand is already open).
        assert scene.act(scene.arm.angles_to_command(first)) == 48
        assert not scene.is_success()
        for angles in rest:
            scene.act(scene.arm.angles_to_command(angles))
        assert scene.is_success()
        # A target beyond max_action_duration is cut off there.
        far = scene.arm.angles_to_command([1.2, 1.2, 0.98, -0.8])
        assert scene.act(far) == arm.max_steps_per_action(smoke_params.scene.physics_hz)
    with GrabLiftScene(smoke_params.scene, smoke_params.camera, smoke_params.arm, smoke_params.grasp) as scene:
        scene.reset(np.random.default_rng(2))
        assert scene.act(scene.arm.angles_to_command(first)) == smoke_params.arm.steps_per_action(240)


def test_delta_actions_move_each_target_by_command_times_speed(smoke_params):
    arm = smoke_params.arm.model_copy(update={"action_mode": "delta"})
    with GrabLiftScene(smoke_params.scene, smoke_params.camera, arm, smoke_params.grasp) as scene:
        scene.reset(np.random.default_rng(2))
        home = np.array([arm.home[j] for j in ARM_JOINTS])
        assert scene.act(np.zeros(4)) == arm.steps_per_action(smoke_params.scene.physics_hz)
        np.testing.assert_allclose(scene.arm.targets, home)
        scene.act(np.array([1.0, 0.0, -0.5, 0.0]))
        np.testing.assert_allclose(scene.arm.targets, home + [0.1, 0.0, -0.3, 0.0])
        scene.act(np.array([0.0, -1.0, 0.0, 1.0]))  # elbow and shoulder roll start at their range limits
        np.testing.assert_allclose(scene.arm.targets, home + [0.1, 0.0, -0.3, 0.0])
        # The scripted grasp as delta actions: descend 2, close 2, lift 4.
        scene.reset(np.random.default_rng(2))
        for command in [[1, 0, 0, 0]] * 2 + [[0, 0, -1, 0]] * 2 + [[-1, 0, 0, 0]] * 4:
            scene.act(np.array(command, float))
        assert scene.is_success()


def test_evaluation_scores_a_scripted_grasp_1_and_holding_still_0(env_settings, smoke_params, resources):
    settings = _settings(env_settings, arm={"action_mode": "reach"})
    env = wrap(make(settings), "rewards15", resources / "rewards15")
    try:
        arm = env.unwrapped.scene.arm
        grasp = OpenLoopPolicy([arm.angles_to_command(a) for a in _grasp_angles(smoke_params.demo)])
        still = OpenLoopPolicy([arm.angles_to_command([smoke_params.arm.home[j] for j in
                                                        ARM_JOINTS])])
        grasped = summarize(evaluate(grasp, env, 1, 2, min_episodes=4))  # seeds 2..5
        held = summarize(evaluate(still, env, 1, 2, min_episodes=2))
        seen = []  # on_step sees every step's info, after the step, in order
        watched = traced_episode(grasp, env, 2, lambda e, info: seen.append((e is env, bool(info["is_success"]))))
    finally:
        env.close()
    assert grasped["episodes"] == 4 and grasped["gt_success_rate"] == 1.0
    assert held["episodes"] == 2 and held["gt_success_rate"] == 0.0
    assert seen == [(True, gt) for gt in watched.gt] and watched.gt[-1]


def test_the_scripted_demonstrator_replays_its_cycle_each_episode_with_noise_seeded_per_episode(env_settings,
                                                                                                 smoke_params):
    from pepperlift.rl.demonstrations import ScriptedDemonstrator, grasp_cycle

    arm = smoke_params.arm.model_copy(update={"action_mode": "reach"})
    cycle = grasp_cycle(smoke_params.demo, arm)
    env = make(_settings(env_settings, arm={"action_mode": "reach"}))
    try:
        clean = evaluate(ScriptedDemonstrator(cycle, 0.0, 7), env, 1, 2, min_episodes=4)  # seeds 2..5
        noisy = ScriptedDemonstrator(cycle, 0.05, 7)
        forward = [noisy.predict(None)[0] for _ in range(3)]
        noisy.start_episode(9)
        other_episode = noisy.predict(None)[0]
        noisy.start_episode(0)
        again = [noisy.predict(None)[0] for _ in range(3)]
    finally:
        env.close()
    assert summarize(clean)["gt_success_rate"] == 1.0  # the clean grasp lifts, as the open-loop one does
    first = clean[0]
    assert first.length <= len(cycle) * 3 and first.gt_success
    played = ScriptedDemonstrator(cycle, 0.0, 7)
    played.start_episode(2)
    assert [played.predict(None)[0].tolist() for _ in range(len(cycle) + 1)] == \
        [np.float32(c).tolist() for c in cycle + cycle[:1]]  # from its start, then again
    np.testing.assert_array_equal(forward, again)  # episode 0's noise, whatever ran between
    assert not np.array_equal(forward[0], other_episode)
    assert all(np.max(np.abs(a - np.asarray(c, np.float32))) > 0 for a, c in zip(forward, cycle))
    with pytest.raises(ValueError, match="at least one command"):
        ScriptedDemonstrator([], 0.0, 0)


def test_deviations_name_every_lever_that_is_on(smoke_params):
    assert env_deviations(smoke_params.arm, smoke_params.env) == []
    notes = env_deviations(smoke_params.arm.model_copy(update={"action_mode": "reach"}),
                           smoke_params.env.model_copy(update={"reward_temperature": 3.0, "success_bootstrap": True,
                                                               "action_margin": 0.1}))
    assert [note.split(" ")[0] for note in notes] == ["reward", "episodes", "actions", "reach"]
    assert "|a| >= 0.909 is a range's bound" in notes[2]


def test_open_loop_policy_reads_the_step_off_the_padding():
    policy = OpenLoopPolicy([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]])
    history = [0.0] * 14 + [0.01]
    for step, expected in enumerate([0, 1, 2, 2, 2]):
        np.testing.assert_array_equal(policy.predict(np.asarray(history, np.float32))[0], policy.commands[expected])
        history = history[1:] + [0.02 * (step + 1)]
    with pytest.raises(ValueError, match="at least one command"):
        OpenLoopPolicy([])


def test_wilson_interval_and_summary_have_exact_values():
    assert wilson_interval(0, 10) == pytest.approx((0.0, 0.277533), abs=1e-6)
    assert wilson_interval(5, 10) == pytest.approx((0.236593, 0.763407), abs=1e-6)
    assert wilson_interval(100, 100) == pytest.approx((0.963006, 1.0), abs=1e-6)
    with pytest.raises(ValueError, match="successes <= n"):
        wilson_interval(3, 2)
    episodes = [Episode(0, rewards=[0.1, 0.6], predicted=[0.01, 0.95], gt=[False, True], ended_on_success=True),
                Episode(1, rewards=[0.2, 0.2, 0.2], predicted=[0.02, 0.02, 0.92], gt=[False] * 3,
                        ended_on_success=True),
                Episode(2, rewards=[0.1], predicted=[0.01], gt=[False], ended_on_success=False)]
    summary = summarize(episodes)
    assert summary == {
        "episodes": 3, "timesteps": 6, "avg_reward": pytest.approx((0.96 + 0.96 + 0.01) / 3, abs=1e-6),
        "avg_env_reward": pytest.approx((0.7 + 0.6 + 0.1) / 3, abs=1e-6),
        "avg_task_success_pct": pytest.approx(100 * (0.95 + 0.92 + 0.01) / 3, abs=1e-4),
        "predicted_success_rate": pytest.approx(2 / 3, abs=1e-6), "gt_success_rate": pytest.approx(1 / 3, abs=1e-6),
        "gt_success_ci95": [pytest.approx(v, abs=1e-6) for v in wilson_interval(1, 3)],
        "disagreement_rate": pytest.approx(1 / 3, abs=1e-6), "mean_episode_length": 2.0,
    }


def test_mcnemar_and_the_paired_counts_have_exact_values():
    from pepperlift.core.stats import mcnemar_exact, paired_counts
    from pepperlift.rl.evaluation import paired_gt

    assert mcnemar_exact(0, 0) == 1.0 and mcnemar_exact(3, 3) == 1.0
    assert mcnemar_exact(5, 0) == mcnemar_exact(0, 5) == pytest.approx(2 / 32)
    assert mcnemar_exact(9, 1) == pytest.approx(2 * 11 / 1024)
    assert mcnemar_exact(300, 200) == pytest.approx(8.940067e-06, rel=1e-6)  # scipy.stats.binomtest(200, 500)
    with pytest.raises(ValueError, match="counts >= 0"):
        mcnemar_exact(-1, 2)
    assert paired_counts([True, True, False, False], [True, False, True, False]) == {
        "policy_only": 1, "control_only": 1, "both": 1, "neither": 1, "mcnemar_p": 1.0}
    with pytest.raises(ValueError, match="as many control episodes"):
        paired_counts([True], [True, False])
    lifted, missed = Episode(7, gt=[False, True]), Episode(8, gt=[False])
    assert paired_gt([lifted, missed], [Episode(7, gt=[False]), Episode(8, gt=[True])])["policy_only"] == 1
    with pytest.raises(ValueError, match="same reset seeds"):
        paired_gt([lifted, missed], [Episode(8), Episode(7)])


def _cell(setting, algorithm, seed, gt, disagreement=0.0, first=None):
    return {"setting": setting, "algorithm": algorithm, "seed": seed, "overrides": {}, "deviations": [],
            "first_gt_success_step": first,
            "train": {"gt_success_rate": gt / 2},
            "validation": {"episodes": 30, "gt_success_rate": gt, "predicted_success_rate": gt,
                           "disagreement_rate": disagreement, "avg_reward": 1.0}}


def test_ablation_aggregates_over_seeds_and_chooses_on_validation():
    cells = [_cell("a", "ddpg", 0, 0.2, 0.1, 500), _cell("a", "ddpg", 1, 0.4, 0.1),
             _cell("b", "ddpg", 0, 0.3, 0.0, 700), _cell("b", "ddpg", 1, 0.3, 0.0, 900)]
    rows = aggregate(cells, ["a", "b"], ["ddpg"])
    assert rows["a-ddpg"]["gt_success_rate"] == {"mean": 0.3, "std": 0.1, "best": 0.4}
    assert rows["a-ddpg"]["first_gt_success_step"] == [500, None]
    assert rows["a-ddpg"]["kept_step"] == [None, None]  # no checkpoint selection: each seed kept its last actor
    selected = [{**cells[0], "selection": {"chosen_step": 6000}}, {**cells[1], "selection": None}]
    assert aggregate(selected, ["a"], ["ddpg"])["a-ddpg"]["kept_step"] == [6000, None]
    assert "| 500, – | 6000, last |" in markdown(aggregate(selected, ["a"], ["ddpg"]), "a", "rewards15", 10000, 200000)
    assert winner(rows, ["a", "b"]) == "b"  # same mean GT success, less disagreement
    # A setting that has not run yet has no row, cannot win, and is named by the report.
    partial = aggregate(cells, ["a", "c"], ["ddpg", "td3"])
    assert list(partial) == ["a-ddpg"] and winner(partial, ["c", "a"]) == "a"
    # A setting run for one seed only cannot beat one run for all (here: it would, on its one good seed).
    lucky = aggregate(cells + [_cell("d", "ddpg", 0, 0.9, 0.0)], ["a", "b", "d"], ["ddpg"])
    assert winner(lucky, ["a", "b", "d"]) == "d" and winner(lucky, ["a", "b", "d"], cells=2) == "b"
    assert winner(aggregate([_cell("d", "ddpg", 0, 0.9, 0.0)], ["d"], ["ddpg"]), ["d"], cells=2) == "d"  # none complete
    # 174 of 180 validation episodes each: a tie on GT success (0.955556 and 0.977778 average to
    # 0.9666669999999999 in floats, not 0.966667), broken by disagreement.
    tied = aggregate([_cell("e", algo, seed, gt, 0.0) for algo, gts in (("ddpg", (1.0, 0.966667, 0.9)),
                                                                          ("td3", (1.0, 1.0, 0.933333)))
                      for seed, gt in enumerate(gts)]
                     + [_cell("f", algo, seed, gt, 0.033333 * (seed != 1)) for algo, gts in
                        (("ddpg", (1.0, 0.933333, 0.966667)), ("td3", (0.966667,) * 3)) for seed, gt in enumerate(gts)],
                     ["f", "e"], ["ddpg", "td3"])
    assert winner(tied, ["f", "e"]) == "e"
    with pytest.raises(ValueError, match="no ablation row to choose from"):
        winner({}, ["a"])
    text = markdown(partial, "a", "rewards15", 10000, 200000, missing=["c-ddpg-rewards15-s0"])
    assert "Not run yet (1 cells, left out of the rows above): c-ddpg-rewards15-s0." in text
    assert "trains" not in text
    assert "The main pipeline trains `policy.setting` **a**.\n" in markdown(partial, "a", "rewards15", 10000, 200000,
                                                                           trained="a")
    assert "**b**, not the chosen setting" in markdown(partial, "a", "rewards15", 10000, 200000, trained="b")


def test_ablation_rows_trained_with_another_reward_model_are_marked_and_cannot_win():
    lock = {"stages": {"ablation_cell@a-ddpg-0": {"deps": [{"path": "stages/x.py", "md5": "s"},
                                                           {"path": "models/reward", "md5": "old.dir"}]},
                       "export_reward": {"outs": [{"path": "models/reward", "md5": "new.dir"}]}}}
    assert dep_hash(lock, "ablation_cell@a-ddpg-0", "models/reward") == "old.dir"
    assert dep_hash(lock, "ablation_cell@b-ddpg-0", "models/reward") is None
    assert out_hash(lock, "models/reward") == "new.dir" and out_hash(lock, "models/pca") is None
    cells = [_cell("a", "ddpg", 0, 0.9), _cell("b", "ddpg", 0, 0.5), _cell("c", "ddpg", 0, 0.7)]
    hashes = {("a", "ddpg", 0): "old.dir", ("b", "ddpg", 0): "new.dir"}  # c: not in the lock
    rows = aggregate(cells, ["a", "b", "c"], ["ddpg"], hashes, "new.dir")
    assert [rows[k]["current_reward_model"] for k in ("a-ddpg", "b-ddpg", "c-ddpg")] == [False, True, False]
    assert rows["a-ddpg"]["reward_models"] == ["old.dir"]
    assert winner(rows, ["a", "b", "c"]) == "b"  # a scores higher, on a reward model that is not today's
    stale_only = {k: v for k, v in rows.items() if k != "b-ddpg"}
    assert winner(stale_only, ["a", "b", "c"]) == "a"  # no current row: the best of what there is
    text = markdown(rows, "b", "rewards15", 10000, 200000)
    assert "| a † | DDPG |" in text and "| b **(chosen)** | DDPG |" in text and "| c † | DDPG |" in text
    assert "dvc.lock records old.dir, unrecorded" in text
    assert "†" not in markdown(aggregate(cells, ["a"], ["ddpg"]), "a", "rewards15", 10000, 200000)


def _revalidation(setting, algorithm, seed, gt, disagreement=0.0, matches=True, episodes=200):
    return {"cell": f"{setting}-{algorithm}-rewards15-s{seed}", "matches_cell_validation": matches,
            "validation": {"episodes": episodes, "gt_success_rate": gt, "predicted_success_rate": gt,
                           "disagreement_rate": disagreement, "avg_reward": 1.0}}


def _revalidation_lock(cells: dict[str, tuple[str | None, str | None]]) -> dict:
    """ablation/dvc.lock with, per cell (setting, algorithm, seed), the actor its ablation_cell wrote and the one
    its ablation_revalidate scored (None: that stage has no entry)."""
    stages = {}
    for (setting, algorithm, seed), (written, scored) in cells.items():
        actor = f"models/ablation/{setting}-{algorithm}-rewards15-s{seed}"
        stages[f"ablation_cell@{setting}-{algorithm}-{seed}"] = {"outs": [{"path": actor, "md5": written}]}
        if scored is not None:
            stages[f"ablation_revalidate@{setting}-{algorithm}-{seed}"] = {"deps": [{"path": actor, "md5": scored}]}
    return {"stages": stages}


def test_revalidation_settings_and_episodes_are_checked_before_anything_runs():
    run = ["a", "b"]
    assert parse_revalidation({"revalidation": {"episodes": 200, "settings": ["b"]}}, run, 30) == (200, ["b"])
    for raw, message in [({"revalidation": {"episodes": 200}}, "needs exactly"),
                         ({"revalidation": {"episodes": 200, "settings": ["a"], "seeds": [0]}}, "needs exactly"),
                         (None, "needs exactly"),
                         ({"revalidation": {"episodes": 30, "settings": ["a"]}}, "above ablation.validation_episodes \\(30\\)"),
                         ({"revalidation": {"episodes": True, "settings": ["a"]}}, "revalidation.episodes"),
                         ({"revalidation": {"episodes": "200", "settings": ["a"]}}, "revalidation.episodes"),
                         ({"revalidation": {"episodes": 200, "settings": []}}, "non-empty list"),
                         ({"revalidation": {"episodes": 200, "settings": "a"}}, "non-empty list"),
                         ({"revalidation": {"episodes": 200, "settings": ["a", "c"]}}, "\\['c'\\] are not"),
                         ({"revalidation": {"episodes": 200, "settings": ["a", "a"]}}, "one is repeated")]:
        with pytest.raises(ValueError, match=message):
            parse_revalidation(raw, run, 30, source="x.yaml")
    # The committed file names settings the committed study runs.
    root = Path(__file__).resolve().parent.parent
    ablation = yaml.safe_load((root / "params.yaml").read_text())["ablation"]
    episodes, settings = parse_revalidation(yaml.safe_load((root / "ablation" / "revalidation.yaml").read_text()),
                                            ablation["run"], ablation["validation_episodes"])
    assert episodes > ablation["validation_episodes"] and settings


def test_revalidated_actors_replace_their_cells_figures_and_can_break_a_tie():
    # Two settings tied on 30 episodes a cell; on 200 episodes of the same actors, b lifts more.
    cells = [_cell(s, "ddpg", seed, 29 / 30) for s in ("a", "b") for seed in (0, 1)]
    names = [f"{s}-ddpg-rewards15-s{seed}" for s in ("a", "b") for seed in (0, 1)]
    assert winner(aggregate(cells, ["a", "b"], ["ddpg"]), ["a", "b"]) == "a"  # tie: the earlier setting
    records = {f"{s}-ddpg-rewards15-s{seed}": _revalidation(s, "ddpg", seed, gt)
               for s, gts in (("a", (0.94, 0.95)), ("b", (0.97, 0.975))) for seed, gt in enumerate(gts)}
    lock = _revalidation_lock({(s, "ddpg", seed): ("h", "h") for s in ("a", "b") for seed in (0, 1)})
    merged, stale, pending = revalidated(cells, records, lock, "rewards15", names)
    rows = aggregate(merged, ["a", "b"], ["ddpg"])
    assert stale == [] and pending == [] and winner(rows, ["a", "b"]) == "b"
    assert revalidation_done(records, stale, pending) == {}
    assert rows["b-ddpg"]["gt_success_rate"] == {"mean": 0.9725, "std": 0.0025, "best": 0.975}
    assert rows["b-ddpg"]["validation_episodes"] == [200, 200]
    assert rows["b-ddpg"]["cell_validation_gt_success_rate"] == [pytest.approx(29 / 30)] * 2
    assert cells[0]["validation"]["episodes"] == 30  # the inputs are left as they were
    text = markdown(rows, "b", "rewards15", 10000, 200000)
    assert "| 200, 200 |" in text and "the cells' own GT success %: a DDPG 96.7, 96.7; b DDPG 96.7, 96.7." in text
    assert "Revalidations left out" not in text and "Revalidation incomplete" not in text
    # Not used: one scored another actor than the cell holds now, one has no lock entry, one whose first
    # episodes came out otherwise than the cell's own; the cell keeps its own figures.
    lock = _revalidation_lock({("a", "ddpg", 0): ("h", "h"), ("a", "ddpg", 1): ("h", "h"),
                               ("b", "ddpg", 0): ("new", "old"), ("b", "ddpg", 1): ("h", None)})
    merged, stale, pending = revalidated(cells, records, lock, "rewards15")  # no completeness asked: a's are used
    assert stale == ["b-ddpg-rewards15-s0", "b-ddpg-rewards15-s1"] and pending == []
    rows = aggregate(merged, ["a", "b"], ["ddpg"])
    assert rows["b-ddpg"]["validation_episodes"] == [30, 30] and winner(rows, ["a", "b"]) == "b"  # a: 94.5 %
    records["a-ddpg-rewards15-s0"]["matches_cell_validation"] = False
    merged, stale, pending = revalidated(cells, records, lock, "rewards15")
    assert stale == ["a-ddpg-rewards15-s0", "b-ddpg-rewards15-s0", "b-ddpg-rewards15-s1"]
    text = markdown(aggregate(merged, ["a", "b"], ["ddpg"]), "a", "rewards15", 10000, 200000, left_out=stale)
    assert "Revalidations left out (3: " in text and "a-ddpg-rewards15-s0, b-ddpg-rewards15-s0" in text


def test_an_incomplete_revalidation_is_reported_but_changes_no_row_and_no_choice():
    # Of the four cells the revalidation covers, one was scored (and could be used), one scored an older actor
    # and two have no record: every row keeps its cells' own 30 episodes, so the choice stays the tie's.
    cells = [_cell(s, "ddpg", seed, 29 / 30) for s in ("a", "b") for seed in (0, 1)]
    names = [f"{s}-ddpg-rewards15-s{seed}" for s in ("a", "b") for seed in (0, 1)]
    records = {"b-ddpg-rewards15-s0": _revalidation("b", "ddpg", 0, 0.985),
               "b-ddpg-rewards15-s1": _revalidation("b", "ddpg", 1, 0.99)}
    lock = _revalidation_lock({("a", "ddpg", 0): ("h", None), ("a", "ddpg", 1): ("h", None),
                               ("b", "ddpg", 0): ("h", "h"), ("b", "ddpg", 1): ("new", "old")})
    merged, stale, pending = revalidated(cells, records, lock, "rewards15", names)
    assert merged == cells and stale == ["b-ddpg-rewards15-s1"]
    assert pending == ["a-ddpg-rewards15-s0", "a-ddpg-rewards15-s1", "b-ddpg-rewards15-s1"]
    rows = aggregate(merged, ["a", "b"], ["ddpg"])
    assert rows["b-ddpg"]["validation_episodes"] == [30, 30] and winner(rows, ["a", "b"]) == "a"
    done = revalidation_done(records, stale, pending)
    assert done == {"b-ddpg-rewards15-s0": {"gt_successes": 197, "episodes": 200}}
    text = markdown(rows, "a", "rewards15", 10000, 200000, left_out=stale, pending=pending, done=done)
    assert ("Revalidation incomplete (3 cells still to score: a-ddpg-rewards15-s0, a-ddpg-rewards15-s1, "
            "b-ddpg-rewards15-s1)") in text
    assert "Scored so far (GT lifts of episodes): b-ddpg-rewards15-s0 197 of 200." in text
    assert "Rows with more validation episodes" not in text
    # The last records arrive: the revalidation is complete and its figures decide.
    records["a-ddpg-rewards15-s0"] = _revalidation("a", "ddpg", 0, 0.95)
    records["a-ddpg-rewards15-s1"] = _revalidation("a", "ddpg", 1, 0.95)
    lock = _revalidation_lock({(s, "ddpg", seed): ("h", "h") for s in ("a", "b") for seed in (0, 1)})
    merged, stale, pending = revalidated(cells, records, lock, "rewards15", names)
    assert stale == pending == [] and winner(aggregate(merged, ["a", "b"], ["ddpg"]), ["a", "b"]) == "b"


def test_the_ablation_report_without_a_reward_model_names_it_and_writes_nothing(tmp_path):
    # A copy of the committed study (cells, lock files, params) without models/reward: the stage must say which
    # file is missing and how to make it, and leave metrics/ablation.json and reports/ablation.md as they were.
    root = Path(__file__).resolve().parent.parent
    for folder in ("stages", "ablation", "metrics/ablation"):
        shutil.copytree(root / folder, tmp_path / folder)
    for name in ("params.yaml", "dvc.lock", "metrics/ablation.json", "reports/ablation.md"):
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(root / name, tmp_path / name)
    before = {name: (tmp_path / name).read_bytes() for name in ("metrics/ablation.json", "reports/ablation.md")}
    result = subprocess.run([sys.executable, "stages/ablation_report.py"], cwd=tmp_path, capture_output=True,
                            text=True, timeout=300)
    assert result.returncode == 2, result.stderr[-2000:]
    assert "models/reward/manifest.json" in result.stderr and "dvc repro export_reward" in result.stderr
    assert {name: (tmp_path / name).read_bytes() for name in before} == before
