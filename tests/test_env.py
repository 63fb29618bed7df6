"""PepperGrabLift-v0 and the state representations: API checks, determinism, spaces, reward history."""

from __future__ import annotations

import json
import warnings

import gymnasium as gym
import numpy as np
import pytest

from pepperlift.core.artifacts import ArtifactError
from pepperlift.rl.env import ENV_ID, make
from pepperlift.rl.representations import REPRESENTATIONS, PixelObservation, RewardHistory, get, wrap

NAMES = sorted(REPRESENTATIONS)


def _env(settings, resources, name):
    return wrap(make(settings), name, resources / name)


def _actions(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1, 1, size=(n, 4)).astype(np.float32)


@pytest.mark.parametrize("name", NAMES)
def test_api_checks_pass(env_settings, resources, name):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = _env(env_settings, resources, name)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "env is wrapped" and float-bounds notes; failures still raise
            # The close check re-creates the env from env.spec, wrappers included (RecordConstructorArgs).
            check_env(env, skip_render_check=True)
            sb3_check_env(env, warn=False)
    finally:
        env.close()
    env.close()


@pytest.mark.parametrize("name", NAMES)
def test_observations_lie_in_the_declared_space(env_settings, resources, name):
    env = _env(env_settings, resources, name)
    try:
        observation, _ = env.reset(seed=1)
        assert env.observation_space.contains(observation)
        for action in _actions(4):
            observation, reward, *_ = env.step(action)
            assert env.observation_space.contains(observation), name
            assert 0.0 <= reward <= 1.0
    finally:
        env.close()


def test_same_seed_and_actions_give_the_same_episode(env_settings, resources):
    def episode(env, seed):
        observations, rewards = [env.reset(seed=seed)[0]], []
        for action in _actions(6):
            observation, reward, *_ = env.step(action)
            observations.append(observation)
            rewards.append(reward)
        return observations, rewards

    first, second = _env(env_settings, resources, "pixels_80x60"), _env(env_settings, resources, "pixels_80x60")
    try:
        a = episode(first, 5)
        episode(first, 9)  # another episode in between must not leak into the next
        b, c = episode(first, 5), episode(second, 5)
        other = episode(second, 6)
    finally:
        first.close()
        second.close()
    for run in (b, c):
        assert run[1] == a[1]
        for x, y in zip(run[0], a[0]):
            np.testing.assert_array_equal(x, y)
    assert not np.array_equal(other[0][0], a[0][0]), "a different seed should place the cubes differently"


def test_rewards15_holds_exactly_the_last_15_rewards(env_settings, resources):
    env = _env(env_settings, resources, "rewards15")
    try:
        observation, info = env.reset(seed=2)
        expected = [0.0] * 14 + [info["reward"]]
        np.testing.assert_array_equal(observation, np.asarray(expected, np.float32))
        for step, action in enumerate(_actions(20), start=1):
            observation, reward, terminated, truncated, info = env.step(action)
            expected = (expected + [reward])[-15:]
            np.testing.assert_array_equal(observation, np.asarray(expected, np.float32))
            if terminated or truncated:
                break
    finally:
        env.close()


def test_the_combined_state_is_the_pca_features_then_the_reward_history(env_settings, resources):
    """pca50_rewards15 = pca50's observation of the same frame, then rewards15's, step by step (same seed, actions)."""
    envs = {name: _env(env_settings, resources, name) for name in ("pca50_rewards15", "pca50", "rewards15")}
    try:
        observed = {name: [env.reset(seed=3)[0]] for name, env in envs.items()}
        for action in _actions(6, seed=1):
            for name, env in envs.items():
                observed[name].append(env.step(action)[0])
        assert envs["pca50_rewards15"].observation_space.shape == (observed["pca50"][0].size + 15,)
        for combined, pca, rewards in zip(observed["pca50_rewards15"], observed["pca50"], observed["rewards15"]):
            np.testing.assert_array_equal(combined, np.concatenate([pca, rewards]))
            assert combined.dtype == np.float32
    finally:
        for env in envs.values():
            env.close()


def test_the_reward_history_pad_is_a_deviation_only_where_a_state_holds_the_history(smoke_params):
    from pepperlift.rl.spec import TrainSpec

    policy = smoke_params.policy.model_copy(update={"timesteps": {**smoke_params.policy.timesteps, "pca50_rewards15": 10}})
    padded = smoke_params.model_copy(update={"env": smoke_params.env.model_copy(update={"reward_history_pad": 0.5}),
                                             "policy": policy})
    for name in ("rewards15", "pca50_rewards15", "pca50"):
        notes = TrainSpec.from_params(padded, "td3", name, 0).env_deviations
        assert any("history starts filled with 0.5" in note for note in notes) == get(name).reward_history, name


def test_info_carries_prediction_and_ground_truth(env_settings, resources):
    env = _env(env_settings, resources, "rewards15")
    try:
        env.reset(seed=0)
        _, reward, terminated, _, info = env.step(_actions(1)[0])
        assert info["predicted_success"] == info["reward"] == reward  # temperature 1: the probability itself
        assert info["ended_on_success"] is terminated is (reward >= env_settings.env.success_threshold)
        assert info["is_success"] is False  # one action from home cannot grasp and lift a cube
    finally:
        env.close()


def test_time_limit_comes_from_registration_and_params(env_settings, smoke_params):
    never = env_settings.env.model_copy(update={"success_threshold": 1.0})  # float32 softmax stays below 1
    env = make(type(env_settings)(**{**env_settings.__dict__, "env": never}))
    try:
        assert env.spec.id == ENV_ID and env.spec.max_episode_steps == smoke_params.env.max_episode_steps
        env.reset(seed=0)
        hold_still = np.zeros(4, np.float32)
        for step in range(1, smoke_params.env.max_episode_steps + 1):
            _, reward, terminated, truncated, _ = env.step(hold_still)
            assert not terminated and reward < 1.0
            assert truncated == (step == smoke_params.env.max_episode_steps)
    finally:
        env.close()
    assert gym.registry[ENV_ID].max_episode_steps == 50  # the paper's limit is the registered default


def test_episode_terminates_at_the_success_threshold(env_settings):
    low = env_settings.env.model_copy(update={"success_threshold": 1e-12})
    env = make(type(env_settings)(**{**env_settings.__dict__, "env": low}))
    try:
        env.reset(seed=0)
        _, reward, terminated, _, _ = env.step(np.zeros(4, np.float32))
        assert reward >= 1e-12 and terminated
    finally:
        env.close()


def test_bad_actions_and_wrapper_arguments_are_refused(env_settings, resources):
    env = make(env_settings)
    try:
        env.reset(seed=0)
        with pytest.raises(ValueError, match="4 finite numbers"):
            env.unwrapped.step(np.array([0.0, np.nan, 0.0, 0.0]))
        with pytest.raises(ValueError, match="4 finite numbers"):
            env.unwrapped.step(np.zeros(3))
        with pytest.raises(ValueError, match="integers >= 36"):
            PixelObservation(env, 20, 20)
        with pytest.raises(ValueError, match="length"):
            RewardHistory(env, 0)
        with pytest.raises(ValueError, match="pad"):
            RewardHistory(env, 15, pad=2.0)
        with pytest.raises(ArtifactError, match="prepared for representation 'pca50'"):
            wrap(env, "embeddings", resources / "pca50")
        with pytest.raises(ValueError, match="unknown representation 'pixels_1x1'"):
            get("pixels_1x1")
    finally:
        env.close()


def test_pca_is_fitted_on_training_sessions_only_and_embeddings_are_imagenet(resources):
    pca = json.loads((resources / "pca50" / "manifest.json").read_text())["pca"]
    assert pca["fitted_on_sessions"] == [0, 1] and pca["components_requested"] == 50
    assert pca["images"] == 32 and pca["components"] == 31  # smoke data: fewer images than components
    encoder = json.loads((resources / "embeddings" / "manifest.json").read_text())["encoder"]
    assert encoder["backbone"] == "efficientnet_lite0" and encoder["dim"] == 1280


def test_tampered_representation_resource_is_refused(env_settings, resources, tmp_path):
    import shutil

    copy = shutil.copytree(resources / "pca50", tmp_path / "pca50")
    path = copy / "pca.npz"
    path.write_bytes(path.read_bytes()[:100])
    with pytest.raises(ArtifactError, match="does not match the manifest"):
        wrap(make(env_settings), "pca50", copy)
