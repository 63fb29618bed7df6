"""Policy training, saving and safe loading (the full grid runs in test_pipeline through DVC)."""

from __future__ import annotations

import json
import re
import shutil
import zipfile

import gymnasium as gym
import numpy as np
import pytest

from pepperlift.rl.selection import CheckpointSelection
from pepperlift.rl.spec import PAPER_TIMESTEPS, PolicyError, TrainSpec, torch_device
from pepperlift.rl.storage import POLICY_FILE, load_policy, save_policy
from pepperlift.rl.training import EpisodeLog, build_env, buffer_size, train_policy

QUICK = {"learning_starts": 40, "batch_size": 16}


@pytest.fixture(scope="module")
def policy_run(env_settings, resources, tmp_path_factory):
    spec = TrainSpec("td3", "rewards15", 3, 120, QUICK, n_envs=1)
    model, log, summary = train_policy(spec, env_settings, resources / "rewards15")
    folder = save_policy(model, tmp_path_factory.mktemp("policies") / spec.name, spec)
    return spec, model, log, summary, folder


def test_training_logs_every_episode_and_reports_deviations(policy_run, env_settings):
    spec, model, log, summary, _ = policy_run
    assert summary["timesteps"] == 120 and model.num_timesteps == 120
    assert sum(e["length"] for e in log.episodes) <= 120 and summary["episodes"] == len(log.episodes) >= 1
    assert summary["paper_protocol"] is False
    assert summary["deviations"][0] == f"120 training timesteps (paper: {PAPER_TIMESTEPS})"
    assert "batch_size=16" in summary["deviations"][1]
    assert "device" not in summary  # trained on the CPU (policy.device: cpu, the default)


def test_policy_device_takes_a_gpu_only_when_asked_and_torch_sees_one():
    import torch

    gpu = torch.cuda.is_available()
    assert torch_device("cpu") == "cpu"
    assert torch_device("auto") == ("cuda" if gpu else "cpu")
    if not gpu:
        with pytest.raises(PolicyError, match="policy.device is cuda but torch sees no GPU here"):
            torch_device("cuda")
    with pytest.raises(ValueError, match="policy.device: 'gpu' is not one of"):
        TrainSpec("td3", "rewards15", 0, 100, device="gpu")


def test_saved_policy_loads_and_acts_like_the_trained_one(policy_run, env_settings, resources):
    spec, model, _, _, folder = policy_run
    loaded, manifest = load_policy(folder)
    assert manifest["algorithm"] == "td3" and manifest["representation"] == "rewards15"
    env = build_env(env_settings, "rewards15", resources / "rewards15")
    try:
        observation, _ = env.reset(seed=4)
        for _ in range(3):
            action, _ = loaded.predict(observation, deterministic=True)
            np.testing.assert_array_equal(action, model.predict(observation, deterministic=True)[0])
            assert env.action_space.contains(np.asarray(action, np.float32))
            observation, *_ = env.step(action)
    finally:
        env.close()


def test_same_seed_trains_the_same_policy_and_saves_the_same_bytes(policy_run, env_settings, resources, tmp_path):
    spec, model, log, _, folder = policy_run
    again, log_again, _ = train_policy(spec, env_settings, resources / "rewards15")
    assert [e["reward"] for e in log_again.episodes] == [e["reward"] for e in log.episodes]
    for a, b in zip(model.policy.state_dict().values(), again.policy.state_dict().values()):
        np.testing.assert_array_equal(a.numpy(), b.numpy())
    saved = save_policy(again, tmp_path / spec.name, spec)
    assert (saved / POLICY_FILE).read_bytes() == (folder / POLICY_FILE).read_bytes()
    assert (saved / "manifest.json").read_bytes() == (folder / "manifest.json").read_bytes()
    data = json.loads(zipfile.ZipFile(saved / POLICY_FILE).read("data"))
    assert data["start_time"] == 0  # no save time, and every memory address in SB3's descriptions blanked:
    assert set(re.findall(r" at (0x[0-9a-f]+)", json.dumps(data))) == {"0x0"}


def test_sac_is_an_extra_algorithm_that_trains_saves_and_loads(env_settings, resources, tmp_path):
    spec = TrainSpec("sac", "rewards15", 5, 60, QUICK, n_envs=1)
    model, log, summary = train_policy(spec, env_settings, resources / "rewards15")
    assert type(model).__name__ == "SAC" and summary["timesteps"] == 60
    loaded, manifest = load_policy(save_policy(model, tmp_path / spec.name, spec))
    assert manifest["algorithm"] == "sac"
    observation = np.linspace(0.0, 0.5, 15, dtype=np.float32)
    np.testing.assert_array_equal(loaded.predict(observation, deterministic=True)[0],
                                  model.predict(observation, deterministic=True)[0])


@pytest.mark.parametrize("damage", ["truncate", "random"])
def test_damaged_policy_zip_is_refused_before_unpickling(policy_run, tmp_path, damage):
    copy = shutil.copytree(policy_run[4], tmp_path / "policy")
    path = copy / "policy.zip"
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2] if damage == "truncate" else np.random.default_rng(1).bytes(len(data)))
    with pytest.raises(PolicyError, match="does not match the manifest"):
        load_policy(copy)


def test_policy_without_manifest_or_with_unknown_algorithm_is_refused(policy_run, tmp_path):
    copy = shutil.copytree(policy_run[4], tmp_path / "policy")
    manifest = json.loads((copy / "manifest.json").read_text())
    (copy / "manifest.json").write_text(json.dumps({**manifest, "algorithm": "ppo"}))
    with pytest.raises(PolicyError, match="unknown algorithm 'ppo'"):
        load_policy(copy)
    (copy / "manifest.json").unlink()
    with pytest.raises(PolicyError, match="no manifest.json"):
        load_policy(copy)


def test_replay_buffer_is_capped_for_images_only():
    image = gym.spaces.Box(0, 255, (240, 320, 3), np.uint8)
    vector = gym.spaces.Box(0, 1, (15,), np.float32)
    assert buffer_size(vector, 4.0) == 1_000_000  # SB3's default stays for vectors
    capped = buffer_size(image, 4.0)
    assert 8000 < capped < 9000 and capped * 2 * 240 * 320 * 3 <= 4e9


def test_episode_log_counts_predicted_and_ground_truth_success_separately():
    log = EpisodeLog(n_envs=2, threshold=0.9)
    info = [{"is_success": False, "predicted_success": 0.1}, {"is_success": True, "predicted_success": 0.2}]
    assert log.update([0.1, 0.2], [False, False], info, 2) == []
    ended = log.update([0.95, 0.3], [True, True], [{"is_success": False, "predicted_success": 0.95},
                                                   {"is_success": False, "predicted_success": 0.3}], 4)
    assert [(e["predicted_success"], e["gt_success"], e["length"]) for e in ended] == [(True, False, 2),
                                                                                       (False, True, 2)]
    assert ended[0]["reward"] == pytest.approx(1.05)


def test_action_noise_sigma_adds_gaussian_exploration_and_is_a_deviation(env_settings, resources):
    from stable_baselines3.common.noise import NormalActionNoise, VectorizedActionNoise

    spec = TrainSpec("ddpg", "rewards15", 3, 60, {**QUICK, "action_noise_sigma": 0.3}, n_envs=2)
    model, log, summary = train_policy(spec, env_settings, resources / "rewards15")
    noise = model.action_noise
    noise = noise.noises[0] if isinstance(noise, VectorizedActionNoise) else noise
    assert isinstance(noise, NormalActionNoise) and np.allclose(noise._sigma, 0.3) and noise._sigma.shape == (4,)
    assert "action_noise_sigma=0.3" in summary["deviations"][1]
    assert summary["hyperparameters"]["action_noise_sigma"] == 0.3


def test_built_env_keeps_numpy_blas_to_one_thread_and_leaves_torch_alone(env_settings, resources):
    import torch
    from threadpoolctl import threadpool_info

    from threadpoolctl import threadpool_limits

    threadpool_limits(2, user_api="blas")  # as a process starts without the tests' one-thread variables
    assert {pool["num_threads"] for pool in threadpool_info() if pool["user_api"] == "blas"} == {2}
    torch_threads = torch.get_num_threads()
    build_env(env_settings, "pca50", resources / "pca50").close()
    blas = [pool["num_threads"] for pool in threadpool_info() if pool["user_api"] == "blas"]
    assert blas and set(blas) == {1}
    assert torch.get_num_threads() == torch_threads


def test_noise_hyperparameters_become_sb3_action_noise():
    from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise

    from pepperlift.rl.training import _sb3_arguments

    space = gym.spaces.Box(-1.0, 1.0, (4,), np.float32)
    normal = _sb3_arguments({"action_noise_sigma": 0.3, "tau": 0.01}, space)
    assert isinstance(normal["action_noise"], NormalActionNoise) and normal["tau"] == 0.01
    np.testing.assert_array_equal(normal["action_noise"]._sigma, np.full(4, 0.3))
    ou = _sb3_arguments({"ou_noise_sigma": 0.5}, space)
    assert isinstance(ou["action_noise"], OrnsteinUhlenbeckActionNoise) and "ou_noise_sigma" not in ou
    np.testing.assert_array_equal(ou["action_noise"]._sigma, np.full(4, 0.5))
    assert "action_noise" not in _sb3_arguments({}, space)


def test_checkpoint_selection_keeps_the_best_scored_actor_and_leaves_training_alone(policy_run, env_settings,
                                                                                    resources):
    from pepperlift.rl.evaluation import evaluate, summarize

    plain_spec, plain_model, plain_log, plain_summary, _ = policy_run
    selection = {"every": 40, "episodes": 2, "seed": 300_000}
    spec = TrainSpec("td3", "rewards15", 3, 120, QUICK, n_envs=1, selection=selection)
    model, log, summary = train_policy(spec, env_settings, resources / "rewards15")
    assert log.csv() == plain_log.csv() and plain_summary["selection"] is None  # the same training, episode for episode
    record = summary["selection"]
    assert [c["step"] for c in record["checkpoints"]] == [40, 80, 120]
    rates = [c["predicted_success_rate"] for c in record["checkpoints"]]
    chosen = max(i for i, rate in enumerate(rates) if rate == max(rates))  # ties: the later checkpoint
    assert record["chosen_step"] == record["checkpoints"][chosen]["step"]
    assert record["chosen_predicted_success_rate"] == max(rates)
    # The model returned is the chosen checkpoint: its scoring episodes give that checkpoint's figures again.
    env = build_env(env_settings, "rewards15", resources / "rewards15")
    try:
        again = summarize(evaluate(model, env, 1, selection["seed"], selection["episodes"]))
    finally:
        env.close()
    assert (again["predicted_success_rate"], again["avg_reward"], again["gt_success_rate"]) == tuple(
        record["checkpoints"][chosen][key] for key in ("predicted_success_rate", "avg_reward", "gt_success_rate"))
    if record["chosen_step"] == 120:  # the last actor: the plain run's
        observation = np.linspace(0.0, 0.5, 15, dtype=np.float32)
        np.testing.assert_array_equal(model.predict(observation, deterministic=True)[0],
                                      plain_model.predict(observation, deterministic=True)[0])
    assert any("checkpoint (every 40 steps, and the last)" in note for note in summary["deviations"])
    # A budget shorter than the interval passes no checkpoint: the last actor, unscored, is the only candidate.
    short = TrainSpec("td3", "rewards15", 3, 120, QUICK, n_envs=1, selection={**selection, "every": 500})
    model, log, summary = train_policy(short, env_settings, resources / "rewards15")
    assert log.csv() == plain_log.csv() and summary["selection"]["checkpoints"] == []
    assert summary["selection"]["chosen_step"] == 120
    np.testing.assert_array_equal(model.predict(np.zeros(15, np.float32), deterministic=True)[0],
                                  plain_model.predict(np.zeros(15, np.float32), deterministic=True)[0])
    # Such a selection builds no scoring env at all (it is made on the first checkpoint only).
    built = []
    unscored = CheckpointSelection(plain_model, lambda: built.append(1), {**selection, "every": 500})
    assert unscored.finish()["checkpoints"] == [] and built == []
    unscored.close()
    with pytest.raises(ValueError, match="policy.selection: every and episodes must be >= 1"):
        TrainSpec("td3", "rewards15", 3, 120, selection={"every": 0, "episodes": 2, "seed": 1})
