"""Learning from scripted demonstrations: the grasp commands, the replay buffer they fill, the
cloning of the actor, the cloning loss in training, and saving such a policy."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from pepperlift.rl.demonstrations import DELTA_GRASP, collect, grasp_angles, grasp_cycle, noisy_commands, pretrain
from pepperlift.rl.env import make
from pepperlift.rl.probing import OpenLoopPolicy
from pepperlift.rl.spec import TrainSpec
from pepperlift.rl.storage import CLONED_FILE, POLICY_FILE, load_policy, policy_zip, save_policy
from pepperlift.rl.training import make_vec_env, train_policy
from pepperlift.rl.representations import wrap
from test_levers import _settings  # one copy of the env-settings override helper

DEMOS = {"episodes": 2, "sigma": 0.0, "bc_steps": 50, "critic_steps": 5, "bc_weight": 1.0}



def _ddpg(vec_env):
    from stable_baselines3 import DDPG

    return DDPG("MlpPolicy", vec_env, seed=1, device="cpu", buffer_size=500, batch_size=8, learning_starts=1)


def test_grasp_cycle_is_the_demo_grasp_as_normalised_reach_commands(smoke_params):
    arm = smoke_params.arm.model_copy(update={"action_mode": "reach"})
    cycle = np.array(grasp_cycle(smoke_params.demo, arm))
    low, high = map(np.array, arm.bounds())
    np.testing.assert_allclose(low + (cycle + 1.0) / 2.0 * (high - low), grasp_angles(smoke_params.demo), atol=1e-5)
    assert cycle.shape == (3, 4) and np.all(np.abs(cycle) <= 1.0)
    assert cycle[0, 2] > cycle[1, 2]  # open, then closed
    delta = smoke_params.arm.model_copy(update={"action_mode": "delta"})
    assert grasp_cycle(smoke_params.demo, delta) == [list(map(float, c)) for c in DELTA_GRASP]
    with pytest.raises(ValueError, match="action_mode reach or delta, got 'incremental'"):
        grasp_cycle(smoke_params.demo, smoke_params.arm.model_copy(update={"action_mode": "incremental"}))


def test_grasp_cycle_with_a_margin_is_the_cycle_the_env_widens_back(smoke_params):
    from pepperlift.rl.env import widen_action

    arm = smoke_params.arm.model_copy(update={"action_mode": "reach"})
    plain = np.array(grasp_cycle(smoke_params.demo, arm))
    narrowed = np.array(grasp_cycle(smoke_params.demo, arm, margin=0.1))
    assert np.all(np.abs(narrowed) <= 1.0 / 1.1 + 1e-6)
    np.testing.assert_allclose(widen_action(narrowed.astype(np.float32), 0.1), plain, atol=2e-6)
    at_bound = np.abs(plain) == 1.0
    assert at_bound.any() and np.all(np.abs(widen_action(narrowed, 0.1))[at_bound] == 1.0)  # exactly the bounds
    delta = smoke_params.arm.model_copy(update={"action_mode": "delta"})
    np.testing.assert_allclose(np.array(grasp_cycle(smoke_params.demo, delta, margin=0.25)) * 1.25, DELTA_GRASP)


def test_noisy_commands_add_the_rng_stream_to_the_cycle_and_clip():
    cycle = np.array([[0.0, 0.5, -0.5, 0.9], [0.2, 0.2, 0.2, 0.2]])
    commands = noisy_commands(cycle, np.array([0, 3, 1]), 0.1, np.random.default_rng(7))
    noise = np.random.default_rng(7).normal(0.0, 0.1, (3, 4))
    assert commands.dtype == np.float32 and commands.shape == (3, 4)
    np.testing.assert_array_equal(commands, np.clip(cycle[[0, 1, 1]] + noise, -1, 1).astype(np.float32))
    assert noisy_commands(cycle, np.array([2]), 5.0, np.random.default_rng(0)).max() <= 1.0
    np.testing.assert_array_equal(noisy_commands(cycle, np.array([1]), 0.0, np.random.default_rng(0)),
                                  cycle[[1]].astype(np.float32))


def test_collect_fills_the_buffer_and_keeps_only_what_the_reward_model_ended(env_settings, resources):
    settings = _settings(env_settings, env={"success_threshold": 1e-12})  # every step is a predicted success
    vec = make_vec_env(settings, "rewards15", resources / "rewards15", 1, 0)
    try:
        model = _ddpg(vec)
        cycle = [[0.1, 0.2, 0.3, 0.4], [-0.1, -0.2, -0.3, -0.4]]
        demos = collect(model, vec, cycle, 3, 0.0, np.random.default_rng(0))
    finally:
        vec.close()
    assert demos.summary() == {"episodes": 3, "steps": 3, "predicted_successes": 3, "cloned_pairs": 3}
    buffer = model.replay_buffer
    assert buffer.pos == 3
    # Each one-step episode plays the cycle's first command; the buffer holds what collect returns.
    np.testing.assert_array_equal(buffer.actions[:3, 0], np.tile(np.float32(cycle[0]), (3, 1)))
    np.testing.assert_array_equal(buffer.actions[:3, 0], demos.actions)
    np.testing.assert_array_equal(buffer.observations[:3, 0], demos.observations)
    assert buffer.dones[:3, 0].tolist() == [1.0, 1.0, 1.0]
    assert np.all(buffer.next_observations[:3, 0, -1] >= 1e-12)  # the terminal observation, not the next reset


def test_collect_refuses_demonstrations_that_never_succeed(env_settings, resources):
    settings = _settings(env_settings, env={"success_threshold": 1.0, "max_episode_steps": 2})
    vec = make_vec_env(settings, "rewards15", resources / "rewards15", 1, 0)
    try:
        with pytest.raises(RuntimeError, match="no demonstration of 2 finished in 4 steps ended on predicted success"):
            collect(_ddpg(vec), vec, [[0.0, 0.0, 0.0, 0.0]], 2, 0.0, np.random.default_rng(0))
    finally:
        vec.close()


def test_pretrain_clones_the_actor_then_fits_only_the_critic(env_settings, resources):
    import torch

    settings = _settings(env_settings, env={"success_threshold": 1e-12})
    vec = make_vec_env(settings, "rewards15", resources / "rewards15", 1, 0)
    try:
        model = _ddpg(vec)
        demos = collect(model, vec, [[0.5, -0.5, 0.25, -0.25]], 4, 0.0, np.random.default_rng(0))
        observations = torch.as_tensor(demos.observations)
        before = float(((model.actor(observations) - torch.as_tensor(demos.actions)) ** 2).mean())
        pretrain(model, demos, bc_steps=300, critic_steps=0, seed=0)
        after = float(((model.actor(observations) - torch.as_tensor(demos.actions)) ** 2).mean())
        assert after < 1e-3 < before
        actor = {k: v.clone() for k, v in model.actor.state_dict().items()}
        critic = {k: v.clone() for k, v in model.critic.state_dict().items()}
        for k, v in model.actor_target.state_dict().items():
            assert torch.equal(v, actor[k])
        pretrain(model, demos, bc_steps=0, critic_steps=10, seed=0)
        assert all(torch.equal(v, actor[k]) for k, v in model.actor.state_dict().items())
        assert not all(torch.equal(v, critic[k]) for k, v in model.critic.state_dict().items())
        assert all(p.requires_grad for p in model.actor.parameters())
    finally:
        vec.close()


def test_training_with_demonstrations_counts_them_and_saves_a_plain_policy(env_settings, resources, tmp_path):
    settings = _settings(env_settings, env={"success_threshold": 1e-12})
    spec = TrainSpec("td3", "rewards15", 2, 40, {"learning_starts": 10, "batch_size": 8}, n_envs=1,
                     demonstrations=DEMOS, demo_cycle=((0.5, -0.5, 0.25, -0.25),))
    cloned = {}

    def keep(after_demonstrations):
        cloned["actor"] = {k: v.clone() for k, v in after_demonstrations.actor.state_dict().items()}
        cloned["steps"] = after_demonstrations.num_timesteps
        cloned["zip"] = policy_zip(after_demonstrations)

    model, log, summary = train_policy(spec, settings, resources / "rewards15", on_cloned=keep)
    assert type(model).__name__ == "TD3WithBC" and model.bc_weight == 1.0
    # The control: the model after the demonstrations and before any RL step, saved beside the trained one.
    assert cloned["steps"] == 0 and model._n_updates > 0
    folder = save_policy(model, tmp_path / "with_clone", spec, cloned=cloned["zip"])
    control, manifest = load_policy(folder, file=CLONED_FILE)
    assert set(manifest["files"]) == {POLICY_FILE, CLONED_FILE}
    for name, value in control.actor.state_dict().items():
        assert torch.equal(value, cloned["actor"][name])
    assert not all(torch.equal(v, model.actor.state_dict()[k]) for k, v in cloned["actor"].items())  # RL moved it
    assert summary["demonstrations"]["steps"] == 2 and summary["demonstrations"]["cloned_pairs"] == 2
    assert summary["timesteps"] == 40 and model.num_timesteps == 38
    assert log.episodes[0]["timesteps"] == 3  # the first learned episode comes after the 2 demonstration steps
    assert any("2 scripted grasp demonstrations" in note for note in summary["deviations"])
    loaded, _ = load_policy(save_policy(model, tmp_path / spec.name, spec))
    assert type(loaded).__name__ == "TD3"
    # Trained again, the same zip to the byte: no save time, memory address or unseeded sampler state in it.
    again, _, _ = train_policy(spec, settings, resources / "rewards15")
    save_policy(again, tmp_path / "again", spec)
    assert (tmp_path / "again" / POLICY_FILE).read_bytes() == (tmp_path / spec.name / POLICY_FILE).read_bytes()
    observation = np.linspace(0.0, 0.5, 15, dtype=np.float32)
    np.testing.assert_array_equal(loaded.predict(observation, deterministic=True)[0],
                                  model.predict(observation, deterministic=True)[0])


def test_demonstrations_are_built_for_ddpg_and_td3_only():
    with pytest.raises(ValueError, match="built for ddpg and td3, not 'sac'"):
        TrainSpec("sac", "rewards15", 0, 100, demonstrations=DEMOS, demo_cycle=((0.0, 0.0, 0.0, 0.0),))
    assert not TrainSpec("sac", "rewards15", 0, 100, demonstrations={**DEMOS, "episodes": 0}).uses_demonstrations


def test_reward_history_pad_comes_from_the_env_config_and_the_open_loop_policy_reads_it(env_settings, resources):
    env = wrap(make(_settings(env_settings, env={"reward_history_pad": 0.5})), "rewards15", resources / "rewards15")
    try:
        observation, info = env.reset(seed=0)
        np.testing.assert_array_equal(observation[:14], np.full(14, 0.5, np.float32))
        assert observation[14] == np.float32(info["reward"])
        policy = OpenLoopPolicy([[0.1] * 4, [0.2] * 4, [0.3] * 4], pad=0.5)
        for step in range(4):
            np.testing.assert_array_equal(policy.predict(observation)[0], np.float32([0.1, 0.2, 0.3, 0.3][step]))
            observation, *_ = env.step(np.zeros(4, np.float32))
    finally:
        env.close()


def test_collect_stops_at_max_steps(env_settings, resources):
    settings = _settings(env_settings, env={"success_threshold": 1e-12})  # one-step episodes
    vec = make_vec_env(settings, "rewards15", resources / "rewards15", 1, 0)
    try:
        model = _ddpg(vec)
        demos = collect(model, vec, [[0.1, 0.2, 0.3, 0.4]], 10, 0.0, np.random.default_rng(0), max_steps=4)
    finally:
        vec.close()
    assert demos.summary() == {"episodes": 4, "steps": 4, "predicted_successes": 4, "cloned_pairs": 4}
    assert model.replay_buffer.pos == 4


def test_image_policies_learn_from_demonstrations_in_the_layout_sb3_stores(env_settings, resources):
    """SB3 transposes image observations to channels first: the demonstrations must go in that way too."""
    settings = _settings(env_settings, env={"success_threshold": 1e-12})
    spec = TrainSpec("ddpg", "pixels_80x60", 0, 12, {"learning_starts": 2, "batch_size": 4, "buffer_size": 50},
                     n_envs=1, demonstrations={**DEMOS, "episodes": 20, "bc_steps": 3, "critic_steps": 2},
                     demo_cycle=((0.5, -0.5, 0.25, -0.25),))
    model, log, summary = train_policy(spec, settings, resources / "pixels_80x60")
    assert summary["demonstrations"]["steps"] == 6  # at most half the budget, though 20 episodes were asked for
    assert model.replay_buffer.observations.shape[-3:] == (3, 60, 80)
    assert summary["timesteps"] == 12 and summary["gradient_updates"] > 0


def test_grid_cells_take_their_representations_demonstration_sizes_and_deviations(default_raw):
    from pepperlift.config.params import parse_params
    from pepperlift.rl.spec import grid_params

    params = grid_params(parse_params(default_raw))
    pixels = TrainSpec.from_params(params, "td3", "pixels_320x240", 0)
    rewards = TrainSpec.from_params(params, "td3", "rewards15", 1)
    assert (pixels.demonstrations["episodes"], pixels.demonstrations["critic_steps"]) == (2, 0)
    assert (rewards.demonstrations["episodes"], rewards.demonstrations["critic_steps"]) == (40, 2000)
    # The default setting's grasp and its two retries (aim.retry_rolls), three targets each, for every cell alike.
    assert pixels.demo_cycle == rewards.demo_cycle and len(pixels.demo_cycle) == 9
    # The rewards15 history padding is a deviation of the rewards15 cells only.
    assert not any("history" in note for note in pixels.deviations())
    assert any("rewards15 history starts filled with 0.5" in note for note in rewards.deviations())
    # Interventions: a key of the cell's demonstrations and a deviation only where a setting turns them on.
    assert "intervene_after" not in rewards.demonstrations and not any("takes over" in n for n in rewards.deviations())
    raw = copy.deepcopy(default_raw)  # the fixture is the session's
    raw["ablation"]["settings"]["demos"]["policy"]["demonstrations"]["intervene_after"] = 20
    on = TrainSpec.from_params(grid_params(parse_params(raw)), "td3", "rewards15", 1)
    assert on.demonstrations["intervene_after"] == 20
    assert any("takes over training episodes still open after 20 steps" in note for note in on.deviations())


def test_an_aim_moves_only_the_grasps_shoulder_roll_and_its_show_pose(smoke_params):
    from pepperlift.config.learning import DemonstrationAim
    from pepperlift.rl.demonstrations import SHOW_POSE

    demo, arm = smoke_params.demo, smoke_params.arm.model_copy(update={"action_mode": "reach"})
    assert grasp_cycle(demo, arm, DemonstrationAim()) == grasp_cycle(demo, arm)  # unset = the demo's grasp
    plain = grasp_angles(demo)
    assert plain[0][3] == demo.shoulder_roll and plain[2][0::2] == [SHOW_POSE[0], demo.closed_hand]
    aimed = grasp_angles(demo, DemonstrationAim(shoulder_roll=-0.02, show_pose=(-0.1, 0.6, -0.3)))
    assert aimed == [[demo.grasp_pitch, demo.elbow_roll, demo.open_hand, -0.02],
                     [demo.grasp_pitch, demo.elbow_roll, demo.closed_hand, -0.02],
                     [-0.1, 0.6, demo.closed_hand, -0.3]]
    only_roll = grasp_angles(demo, DemonstrationAim(shoulder_roll=-0.05))
    assert only_roll[2] == plain[2] and only_roll[0][:3] == plain[0][:3] and only_roll[0][3] == -0.05


def test_an_aim_outside_the_arm_ranges_or_in_delta_mode_is_refused(smoke_params):
    from pepperlift.config.learning import DemonstrationAim

    demo, arm = smoke_params.demo, smoke_params.arm.model_copy(update={"action_mode": "reach"})
    with pytest.raises(ValueError, match=r"RElbowRoll 1.5 not in \[0.00872665, 1.2\]"):
        grasp_cycle(demo, arm, DemonstrationAim(show_pose=(0.1, 1.5, -0.3)))
    with pytest.raises(ValueError, match="aim needs arm.action_mode reach"):
        grasp_cycle(demo, arm.model_copy(update={"action_mode": "delta"}), DemonstrationAim(shoulder_roll=-0.02))


def test_an_aim_reaches_the_cell_and_its_deviations_and_is_bounded_by_the_schema(default_raw):
    import copy

    from pepperlift.config.base import ConfigError
    from pepperlift.config.params import parse_params
    from pepperlift.rl.spec import grid_params

    params = parse_params(default_raw)
    plain = TrainSpec.from_params(grid_params(params, "demos_nominal"), "ddpg", "rewards15", 0)
    aimed = TrainSpec.from_params(grid_params(params, "demos_aimed"), "ddpg", "rewards15", 0)
    assert "aim" not in plain.demonstrations and not any("re-aimed" in note for note in plain.deviations())
    assert aimed.demonstrations["aim"] == {"shoulder_roll": -0.02, "show_pose": [-0.1, 0.6, -0.3]}
    assert any("re-aimed: shoulder_roll=-0.02" in note for note in aimed.deviations())
    assert aimed.demo_cycle[1][:3] == plain.demo_cycle[1][:3] and aimed.demo_cycle[1][3] != plain.demo_cycle[1][3]
    assert not any("arm.ranges" in note for note in plain.deviations())
    assert ("arm.ranges set by setting demos_aimed (commands -1..1 span them): "
            "RShoulderRoll [-0.35, -0.00872665] rad") in aimed.deviations()
    # The pitch setting puts the show pitch at its range's edge: the shown pose is command -1, the rest unchanged.
    edge = TrainSpec.from_params(grid_params(params, "demos_aimed_clipped"), "ddpg", "rewards15", 0)
    assert edge.demo_cycle[2][0] == -1.0 and aimed.demo_cycle[2][0] > -1.0
    assert [step[1:] for step in edge.demo_cycle] == [step[1:] for step in aimed.demo_cycle]
    assert ("arm.ranges set by setting demos_aimed_clipped (commands -1..1 span them): "
            "RShoulderPitch [-0.1, 1.2] rad, RShoulderRoll [-0.35, -0.00872665] rad") in edge.deviations()
    raw = copy.deepcopy(default_raw)
    raw["policy"]["demonstrations"]["aim"] = {"shoulder_roll": 0.3}
    with pytest.raises(ConfigError, match=r"policy\.demonstrations\.aim\.shoulder_roll"):
        parse_params(raw)
    raw = copy.deepcopy(default_raw)
    raw["ablation"]["settings"]["demos_aimed"]["policy"]["demonstrations"]["aim"]["shoulder_roll"] = -0.5
    with pytest.raises(ConfigError, match=r"ablation\.settings\.demos_aimed: .*policy\.demonstrations\.aim: "
                                          r"outside arm\.ranges: shoulder_roll RShoulderRoll -0\.5 not in "
                                          r"\[-0\.35, -0\.00872665\]"):
        grid_params(parse_params(raw), "demos_aimed")


def test_retry_rolls_add_one_attempt_each_closing_at_its_roll(smoke_params, default_raw):
    import copy

    from pepperlift.config.base import ConfigError
    from pepperlift.config.learning import DemonstrationAim
    from pepperlift.config.params import parse_params
    from pepperlift.rl.spec import grid_params

    demo, arm = smoke_params.demo, smoke_params.arm.model_copy(update={"action_mode": "reach"})
    aim = DemonstrationAim(shoulder_roll=-0.02, show_pose=(-0.1, 0.6, -0.3))
    first = grasp_angles(demo, aim)
    retried = grasp_angles(demo, aim.model_copy(update={"retry_rolls": (-0.065, -0.00872665)}))
    assert len(retried) == 9 and retried[:3] == first
    for attempt, roll in ((1, -0.065), (2, -0.00872665)):
        targets = retried[3 * attempt:3 * attempt + 3]
        assert [t[:3] for t in targets] == [t[:3] for t in first] and [t[3] for t in targets] == [roll, roll, -0.3]
    with pytest.raises(ValueError, match="aim needs arm.action_mode reach"):
        grasp_cycle(demo, arm.model_copy(update={"action_mode": "delta"}), DemonstrationAim(retry_rolls=(-0.05,)))
    with pytest.raises(ValueError, match=r"RShoulderRoll -0.5 not in \[-0.35"):
        grasp_cycle(demo, smoke_params.arm.model_copy(update={"action_mode": "reach", "ranges": {
            **smoke_params.arm.ranges, "RShoulderRoll": (-0.35, -0.00872665)}}), DemonstrationAim(retry_rolls=(-0.5,)))
    params = parse_params(default_raw)
    spec = TrainSpec.from_params(grid_params(params, "demos_no_select"), "td3", "rewards15", 0)
    plain = TrainSpec.from_params(grid_params(params, "demos_aimed_clipped_sigma03"), "td3", "rewards15", 0)
    assert len(spec.demo_cycle) == 9 and spec.demo_cycle[:3] == plain.demo_cycle
    assert spec.demonstrations["aim"]["retry_rolls"] == [-0.065, -0.00872665]
    assert "retry_rolls" not in plain.demonstrations["aim"]  # unset stays out of the cell (its deviations unchanged)
    assert any("retry_rolls=[-0.065, -0.00872665]" in note for note in spec.deviations())
    raw = copy.deepcopy(default_raw)
    raw["policy"]["demonstrations"]["aim"] = {"retry_rolls": [0.2]}
    with pytest.raises(ConfigError, match=r"policy\.demonstrations\.aim\.retry_rolls: \[0\.2\] outside RShoulderRoll.s limits"):
        parse_params(raw)


def test_a_policy_learns_to_lift_the_cube_in_the_real_env(smoke_params, default_raw, exported, resources):
    """PepperGrabLift-v0 itself, with the default profile's lever setting (reach actions, the padded reward history,
    scripted demonstrations with cloning) at smoke size: on the same ten seeded episodes, ground truth sees the
    untrained actor lift in none, the actor cloned from the demonstrations and the one after RL in most. The reward
    model is the unit tests' (the smoke capture, 25 epochs): it ends the scripted grasp at its lift (p ≈ 0.98)."""
    import dataclasses

    from pepperlift.rl.env import EnvSettings
    from pepperlift.rl.evaluation import summarize
    from pepperlift.rl.spec import algorithm_class, grid_params
    from pepperlift.rl.training import build_env, play

    params = grid_params(smoke_params, default_raw["policy"]["setting"])
    settings, resource = EnvSettings.from_params(params, exported), resources / "rewards15"
    base = TrainSpec.from_params(params, "td3", "rewards15", 0)
    spec = dataclasses.replace(base, timesteps=150, n_envs=1, torch_threads=1, selection={},
                               demonstrations={**base.demonstrations, "episodes": 10, "bc_steps": 300,
                                               "critic_steps": 50},
                               hyperparameters={**base.hyperparameters, "learning_starts": 20, "batch_size": 32})

    def played(model) -> dict:
        return summarize(play(model, settings, "rewards15", resource, 1, 1000, 10))

    env = build_env(settings, "rewards15", resource)
    try:
        untrained = algorithm_class("td3")("MlpPolicy", env, seed=0, device="cpu")
    finally:
        env.close()
    before, cloned = played(untrained), {}
    model, _, summary = train_policy(spec, settings, resource, on_cloned=lambda m: cloned.update(figures=played(m)))
    after = played(model)
    # Measured on these episodes (TD3 seeds 0 and 1, DDPG seed 0): GT success 0 untrained, 0.7 / 0.9 / 0.7 cloned,
    # 0.6 / 0.9 / 0.8 after 150 steps of RL; the scripted grasp itself lifts in 8 of them.
    assert before["gt_success_rate"] == 0.0, before
    assert summary["demonstrations"]["cloned_pairs"] > 0 and summary["gradient_updates"] > 0, summary
    assert cloned["figures"]["gt_success_rate"] >= 0.4 and after["gt_success_rate"] >= 0.4, (before, cloned, after)


def test_a_tracked_grasp_turns_its_descent_and_close_sideways_and_keeps_within_the_joint_limits(smoke_params):
    from pepperlift.config.learning import DemonstrationAim
    from pepperlift.core.joints import ARM_LIMITS
    from pepperlift.core.joints import ELBOW_REACH, ROLL_REACH
    from pepperlift.rl.demonstrations import GraspAimer

    demo, arm = smoke_params.demo, smoke_params.arm.model_copy(update={"action_mode": "reach", "ranges": {
        **smoke_params.arm.ranges, "RShoulderRoll": (-0.35, -0.00872665), "RElbowRoll": (0.00872665, 1.2)}})
    aim = DemonstrationAim(shoulder_roll=-0.1, retry_rolls=(-0.00872665,), track_cube=True)
    nominal = grasp_angles(demo, aim)
    outwards = grasp_angles(demo, aim, cube_dy=-0.02)  # the cube 2 cm to Pepper's right (-y)
    for index in (0, 1):  # the first attempt's descent and close: the roll turned, the elbow kept
        assert outwards[index][3] == pytest.approx(-0.1 - 0.02 / ROLL_REACH)
        assert outwards[index][:3] == nominal[index][:3]
    assert outwards[2] == nominal[2]  # the lift and show pose do not depend on the cube
    # Inwards (+y) the second attempt starts at the roll's upper limit: the elbow takes all of it.
    inwards = grasp_angles(demo, aim, cube_dy=0.02)
    high = ARM_LIMITS["RShoulderRoll"][1]
    assert inwards[3][3] == high and inwards[3][1] == pytest.approx(demo.elbow_roll + 0.02 / ELBOW_REACH)
    # The first attempt's roll (-0.1) has 0.091 rad to its limit, 3.9 cm: all of 2 cm is the roll's.
    assert inwards[0][3] == pytest.approx(-0.1 + 0.02 / ROLL_REACH) and inwards[0][1] == demo.elbow_roll
    # Far beyond the reach: as far as the ranges go, never an error.
    cycle = np.array(GraspAimer(demo, arm, aim).cycle(cube_dy=-1.0))
    assert np.all(np.abs(cycle) <= 1.0) and cycle[0, 3] == -1.0
    assert GraspAimer(demo, arm, aim.model_copy(update={"track_cube": False})).cycle(cube_dy=-1.0) == \
        grasp_cycle(demo, arm, aim)  # an aimer that does not track ignores the cube


def test_the_reach_constants_are_the_fingers_motion_in_the_simulator(scene, smoke_params):
    """ROLL_REACH and ELBOW_REACH, measured: the fingers' centre at the demo's grasp pose, open hand, moved by each
    joint alone (within 15 %)."""
    from pepperlift.core.joints import ELBOW_REACH, ROLL_REACH

    demo = smoke_params.demo
    fingers = [i for name, i in scene.sim.link_indices("pepper").items() if name.startswith(("RFinger", "RThumb"))]

    def centre(elbow: float, roll: float) -> np.ndarray:
        scene.arm.teleport([demo.grasp_pitch, elbow, demo.open_hand, roll])
        return np.mean([scene.sim.link_pose("pepper", i)[0] for i in fingers], axis=0)

    try:
        start = centre(0.00872665, -0.02)
        by_roll = (start - centre(0.00872665, -0.12))[1] / 0.1
        by_elbow = (centre(0.20872665, -0.02) - start)[1] / 0.2
    finally:
        scene.arm.home()
    assert by_roll == pytest.approx(ROLL_REACH, rel=0.15) and by_elbow == pytest.approx(ELBOW_REACH, rel=0.15)


def test_the_tracking_demonstrator_lifts_cubes_moved_sideways_that_the_open_loop_grasp_misses(
        smoke_params, default_raw, exported):
    """The default setting's grasp with the red cube spread +-5 cm sideways: on the validation resets where it lies
    more than 3.3 cm outwards (-y: past what the retries' shoulder rolls reach), the grasp turned to it lifts where
    the open-loop one does not (on the default profile's first 30 validation resets: open loop 0 of 7 such cubes, turned 7
    of 7)."""
    from pepperlift.config.params import with_overrides
    from pepperlift.rl.demonstrations import GraspAimer, ScriptedDemonstrator
    from pepperlift.rl.env import EnvSettings
    from pepperlift.rl.evaluation import run_episode
    from pepperlift.rl.spec import grid_params

    params = with_overrides(grid_params(smoke_params, default_raw["policy"]["setting"]),
                            {"scene": {"cube_jitter_xy": 0.005, "cube_jitter_y": 0.05}}, source="test")
    env = make(EnvSettings.from_params(params, exported))
    try:
        far = []
        for seed in range(200000, 200040):
            env.reset(seed=seed)
            if env.unwrapped.cube_offset(params.demo.cube)[1] < -0.033:
                far.append(seed)
        far = far[:4]
        assert len(far) == 4
        lifted = {}
        for track in (False, True):
            aim = params.policy.demonstrations.aim.model_copy(update={"track_cube": track})
            aimer = GraspAimer(params.demo, params.arm, aim, params.env.action_margin)
            demonstrator = ScriptedDemonstrator(aimer.cycle(), 0.0, 0, aimer, env)
            lifted[track] = sum(run_episode(demonstrator, env, seed).gt_success for seed in far)
    finally:
        env.close()
    assert lifted[True] >= 3 and lifted[False] <= 1, lifted


def test_interventions_take_over_episodes_still_open_and_hand_back_those_the_reward_model_ended():
    from pepperlift.rl.learners import Interventions, with_pairs

    asked = []
    cycles = {0: [[0.1, 0.2, 0.3, 0.4], [0.5, 0.6, 0.7, 0.8]], 1: [[-0.1, -0.2, -0.3, -0.4]]}

    def cycle_for(i):
        asked.append(i)
        return cycles[i]

    interventions = Interventions(2, 2, cycle_for, 0.0, np.random.default_rng(0))
    policy = np.full((2, 4), 0.9)
    observations = [np.full((2, 3), float(step)) for step in range(5)]
    taken = [interventions.actions(observations[0], policy), interventions.actions(observations[1], policy)]
    assert all(np.array_equal(a, policy) for a in taken) and asked == []  # the first `after` steps: the policy's
    no = [{"ended_on_success": False}] * 2
    assert interventions.ended([False, False], no) == [] and interventions.ended([False, False], no) == []
    third = interventions.actions(observations[2], policy)  # step 2 of both episodes: the demonstrator's
    np.testing.assert_allclose(third, [cycles[0][0], cycles[1][0]], atol=1e-7)
    assert asked == [0, 1]
    assert interventions.ended([False, False], no) == []
    fourth = interventions.actions(observations[3], policy)
    np.testing.assert_allclose(fourth, [cycles[0][1], cycles[1][0]], atol=1e-7)  # each cycle repeats from its start
    kept = interventions.ended([True, True], [{"ended_on_success": True}, {"ended_on_success": False}])
    assert len(kept) == 2  # env 0's two demonstrator steps; env 1 ended by its time limit: nothing to clone
    np.testing.assert_array_equal(kept[0][0], observations[2][0])
    np.testing.assert_allclose(kept[1][1], cycles[0][1], atol=1e-7)
    assert np.array_equal(interventions.actions(observations[4], policy), policy)  # new episodes: the policy's again
    assert interventions.summary() == {"after": 2, "started": 2, "ended_on_success": 1, "demonstrator_steps": 4,
                                       "cloned_pairs": 2}
    pairs = (torch.zeros((1, 3)), torch.zeros((1, 4)))
    grown = with_pairs(pairs, kept)
    assert grown[0].shape == (3, 3) and grown[1].dtype == torch.float32
    torch.testing.assert_close(grown[1][2], torch.tensor(cycles[0][1]))
    assert with_pairs(pairs, []) is pairs
    with pytest.raises(ValueError, match="intervene_after"):
        Interventions(0, 1, cycle_for, 0.0, np.random.default_rng(0))


def test_interventions_play_the_demonstrators_commands_in_training_and_the_policy_still_saves(
        env_settings, resources, tmp_path):
    from stable_baselines3 import TD3

    from pepperlift.rl.learners import Interventions, with_behaviour_cloning

    settings = _settings(env_settings, env={"success_threshold": 2.0, "max_episode_steps": 6})  # nothing ends early
    vec_env = make_vec_env(settings, "rewards15", resources / "rewards15", 1, 0)
    cycle = [[0.5, -0.5, 0.25, -0.25], [-0.5, 0.5, -0.25, 0.25]]
    model = with_behaviour_cloning(TD3)("MlpPolicy", vec_env, seed=1, device="cpu", buffer_size=100, batch_size=8,
                                        learning_starts=1)
    model.demonstration_pairs, model.bc_weight = (torch.zeros((1, 15)), torch.zeros((1, 4))), 1.0
    model.interventions = Interventions(4, 1, lambda i: cycle, 0.0, np.random.default_rng(0))
    model.learn(total_timesteps=18)  # three episodes of 6 steps: steps 4 and 5 of each are the demonstrator's
    actions = model.replay_buffer.actions[:18, 0]
    for episode in range(3):
        np.testing.assert_allclose(actions[episode * 6 + 4: episode * 6 + 6], cycle, atol=1e-6)
        assert not np.allclose(actions[episode * 6 + 3], cycle[1])
    assert model.interventions.summary()["started"] == 3 and model.interventions.summary()["demonstrator_steps"] == 6
    assert len(model.demonstration_pairs[0]) == 1  # none ended on predicted success: nothing new to clone
    loaded, _ = load_policy(save_policy(model, tmp_path / "cell", TrainSpec("td3", "rewards15", 0, 18)))
    assert type(loaded).__name__ == "TD3"
    vec_env.close()


def test_the_spread_study_trains_with_its_own_setting_turned_to_the_cube(default_raw):
    from pepperlift.config.params import parse_params
    from pepperlift.rl.spec import grid_cell, grid_params, spread_cell, spread_params

    raw = copy.deepcopy(default_raw)  # the fixture is the session's
    raw["spread"]["setting"] = "demos_interventions"
    params = parse_params(raw)
    cell = spread_cell(spread_params(params, "0.05"), "td3", "pca50_rewards15", 1)
    assert cell.demonstrations["intervene_after"] == 20 and cell.timesteps == params.spread.timesteps
    assert cell.demo_aimer is not None and cell.demo_aimer.tracks_cube  # spread.track_cube
    grid = grid_cell(grid_params(params), "td3", "pca50_rewards15", 0)  # the grid keeps policy.setting
    assert "intervene_after" not in grid.demonstrations and grid.demo_aimer is None


def test_a_mixed_buffer_draws_its_share_of_every_batch_from_the_demonstrations(env_settings, resources, tmp_path):
    from gymnasium import spaces
    from stable_baselines3.common.buffers import ReplayBuffer

    from pepperlift.rl.learners import mixed_replay_buffer

    buffer = mixed_replay_buffer()(60, spaces.Box(-1, 1, (3,), np.float32), spaces.Box(-1, 1, (4,), np.float32),
                                   device="cpu", demo_fraction=0.25)
    for k in range(40):  # 8 "demonstrations" (reward 1) first, as collect puts them, then 32 other transitions
        buffer.add(np.full((1, 3), k, np.float32), np.full((1, 3), k, np.float32), np.zeros((1, 4), np.float32),
                   np.array([float(k < 8)]), np.array([False]), [{}])
    np.random.seed(0)
    before = buffer.sample(64).rewards.numpy()  # demo_positions 0: SB3's uniform sampling
    buffer.demo_positions = 8
    np.random.seed(0)
    batch = buffer.sample(64).rewards.numpy()
    assert (batch[:16] == 1).all() and 0 < batch[16:].sum() < 48  # a quarter from them, the rest from all 40
    assert before.sum() < batch.sum()
    with pytest.raises(ValueError, match="demo_batch_fraction"):
        mixed_replay_buffer()(60, spaces.Box(-1, 1, (3,)), spaces.Box(-1, 1, (4,)), device="cpu", demo_fraction=1.0)
    # In a cell: the demonstrations are the buffer's first positions, and the saved policy is a plain TD3 zip.
    settings = _settings(env_settings, env={"success_threshold": 1e-12})
    spec = TrainSpec("td3", "rewards15", 2, 30, {"learning_starts": 10, "batch_size": 8}, n_envs=1,
                     demonstrations={**DEMOS, "demo_batch_fraction": 0.5}, demo_cycle=((0.5, -0.5, 0.25, -0.25),))
    model, _, summary = train_policy(spec, settings, resources / "rewards15")
    assert model.replay_buffer.demo_positions == 2 and model.replay_buffer.demo_fraction == 0.5
    assert any("0.5 of every learner batch drawn from the demonstrations" in note for note in summary["deviations"])
    loaded, _ = load_policy(save_policy(model, tmp_path / spec.name, spec))
    assert type(loaded).__name__ == "TD3" and loaded.replay_buffer_class is ReplayBuffer  # SB3's own


def test_layer_norm_in_the_critic_normalises_each_hidden_layer_and_the_policy_loads_with_the_plain_class(
        env_settings, resources, tmp_path):
    from torch import nn

    settings = _settings(env_settings, env={"success_threshold": 1e-12})
    spec = TrainSpec("td3", "rewards15", 2, 30, {"learning_starts": 10, "batch_size": 8, "critic_layer_norm": 1},
                     n_envs=1, demonstrations=DEMOS, demo_cycle=((0.5, -0.5, 0.25, -0.25),))
    model, _, summary = train_policy(spec, settings, resources / "rewards15")
    for critic in (model.critic, model.critic_target):
        for q_net in critic.q_networks:  # SB3's [400, 300]: Linear, LayerNorm, ReLU twice, then the output Linear
            kinds = [type(module) for module in q_net]
            assert kinds == [nn.Linear, nn.LayerNorm, nn.ReLU, nn.Linear, nn.LayerNorm, nn.ReLU, nn.Linear]
    assert not any(isinstance(m, nn.LayerNorm) for m in model.actor.modules())  # the actor is SB3's
    assert any("critic_layer_norm=1" in note for note in summary["deviations"])
    loaded, _ = load_policy(save_policy(model, tmp_path / spec.name, spec))
    assert type(loaded).__name__ == "TD3" and type(loaded.critic).__name__ == "LayerNormCritic"
    observation, action = torch.zeros((1, 15)), torch.zeros((1, 4))
    torch.testing.assert_close(loaded.critic(observation, action)[0], model.critic(observation, action)[0])
