"""The learners' side of learning from demonstrations: SB3 DDPG/TD3 with a cloning loss, interventions and a
replay buffer that mixes the demonstrations into every batch (:mod:`pepperlift.rl.demonstrations` plays them).

Each lever is configured, not copied: :func:`with_behaviour_cloning` subclasses the SB3 algorithm and overrides only
``train`` (the cloning loss after SB3's own update), ``_sample_action`` and ``_store_transition`` (the
demonstrator's takeovers, :class:`Interventions`); :func:`mixed_replay_buffer` overrides only ``ReplayBuffer.sample``.
A saved model loads with the plain SB3 class.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from pepperlift.rl.demonstrations import with_noise


class Interventions:
    """The scripted demonstrator taking over failing training episodes, as HIL-SERL's human does (the script plays
    the teleoperator): once env ``i``'s episode has run ``after`` steps without ending, the demonstrator plays the rest
    of it, its grasp cycle from the start with N(0, ``sigma``) noise on each command, turned to the cube where it is
    at that moment when ``cycle_for`` tracks it (``cycle_for(i)``: env ``i``'s cycle,
    :func:`~pepperlift.rl.demonstrations.tracking_cycles`). Its transitions go into the replay buffer as the policy's
    would; :meth:`ended` hands back the (observation, action) pairs of each intervention the **reward model** ended
    on success, to be cloned with the demonstrations."""

    def __init__(self, after: int, n_envs: int, cycle_for: Callable[[int], list[list[float]]], sigma: float,
                 rng: np.random.Generator) -> None:
        if after < 1:
            raise ValueError("policy.demonstrations.intervene_after: an intervention starts after >= 1 step, "
                             f"got {after}")
        self.after, self.cycle_for, self.sigma, self.rng = int(after), cycle_for, float(sigma), rng
        self.steps = np.zeros(n_envs, dtype=int)       # steps of each env's open episode
        self.cycles: list[np.ndarray | None] = [None] * n_envs  # the cycle of an open intervention
        self.position = np.zeros(n_envs, dtype=int)
        self.pairs: list[list[tuple[np.ndarray, np.ndarray]]] = [[] for _ in range(n_envs)]
        self.started = self.succeeded = self.demonstrator_steps = self.cloned_pairs = 0

    def actions(self, observations: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """This step's actions (normalised, one row per env): the policy's ``actions``, or the demonstrator's in
        the envs it has taken over (from this step on where an episode reaches ``after`` steps)."""
        actions = np.array(actions, copy=True)
        for i in range(len(actions)):
            if self.cycles[i] is None and self.steps[i] >= self.after:
                self.cycles[i] = np.asarray(self.cycle_for(i), dtype=np.float32)
                self.started += 1
            if self.cycles[i] is not None:
                cycle = self.cycles[i]
                actions[i] = with_noise(cycle[self.position[i] % len(cycle)][None], self.sigma, self.rng)[0]
                self.position[i] += 1
                self.demonstrator_steps += 1
                self.pairs[i].append((np.array(observations[i], copy=True), actions[i].copy()))
        self.steps += 1
        return actions

    def ended(self, dones, infos) -> list[tuple[np.ndarray, np.ndarray]]:
        """After the step: the pairs of the interventions that ended on predicted success in it; the envs whose
        episode ended start the next one with the policy."""
        kept = []
        for i, done in enumerate(dones):
            if not done:
                continue
            if self.cycles[i] is not None and infos[i]["ended_on_success"]:
                self.succeeded += 1
                kept += self.pairs[i]
            self.steps[i], self.cycles[i], self.position[i], self.pairs[i] = 0, None, 0, []
        self.cloned_pairs += len(kept)
        return kept

    def summary(self) -> dict:
        return {"after": self.after, "started": self.started, "ended_on_success": self.succeeded,
                "demonstrator_steps": self.demonstrator_steps, "cloned_pairs": self.cloned_pairs}


def mixed_replay_buffer():
    """SB3's ``ReplayBuffer`` drawing ``demo_fraction`` of every batch from the demonstrations, the rest uniformly
    from everything as SB3 does (RLPD's symmetric sampling at 0.5, Ball et al. 2023). The demonstrations are the
    buffer's first ``demo_positions`` positions, where :func:`~pepperlift.rl.demonstrations.collect` put them (set
    it after playing them; 0, the default, samples as SB3 does). Once the buffer wraps, they are overwritten and it
    samples as SB3 does again."""
    from stable_baselines3.common.buffers import ReplayBuffer

    class MixedReplayBuffer(ReplayBuffer):
        def __init__(self, *args, demo_fraction: float = 0.5, **kwargs) -> None:
            super().__init__(*args, **kwargs)
            if not 0.0 < demo_fraction < 1.0:
                raise ValueError(f"policy.demonstrations.demo_batch_fraction: in (0, 1) when on, got {demo_fraction}")
            self.demo_fraction, self.demo_positions = float(demo_fraction), 0

        def sample(self, batch_size: int, env=None):
            if not self.demo_positions or self.full or self.optimize_memory_usage:
                return super().sample(batch_size, env=env)
            demos = int(round(self.demo_fraction * batch_size))
            indices = np.concatenate([np.random.randint(0, min(self.demo_positions, self.pos), size=demos),
                                      np.random.randint(0, self.pos, size=batch_size - demos)])
            return self._get_samples(indices, env=env)

    return MixedReplayBuffer


def with_pairs(pairs, kept: list[tuple[np.ndarray, np.ndarray]]):
    """The cloned (observations, actions) tensors ``pairs`` with ``kept``'s pairs appended (in their dtypes)."""
    if not kept:
        return pairs
    import torch as th

    observations, actions = pairs
    return (th.cat([observations, th.as_tensor(np.stack([o for o, _ in kept]), dtype=observations.dtype)]),
            th.cat([actions, th.as_tensor(np.stack([a for _, a in kept]), dtype=actions.dtype)]))


def with_behaviour_cloning(algorithm_class):
    """``algorithm_class`` (SB3 DDPG or TD3) with a cloning loss on the demonstrations after each update.

    Set ``model.demonstration_pairs = (observations, actions)`` (tensors) and ``model.bc_weight``; a
    weight of 0 or no pairs is the plain algorithm. A saved model loads with the plain class.
    """

    class WithBehaviourCloning(algorithm_class):
        demonstration_pairs = None
        bc_weight = 0.0
        interventions = None  # an Interventions: the demonstrator takes over failing training episodes

        def _sample_action(self, learning_starts, action_noise=None, n_envs=1):
            action, buffer_action = super()._sample_action(learning_starts, action_noise, n_envs)
            if self.interventions is None:
                return action, buffer_action
            buffer_action = self.interventions.actions(self._last_obs, buffer_action)
            return self.policy.unscale_action(buffer_action), buffer_action

        def _store_transition(self, replay_buffer, buffer_action, new_obs, reward, dones, infos) -> None:
            if self.interventions is not None:  # every step: it counts each env's episode steps
                kept = self.interventions.ended(dones, infos)
                if self.demonstration_pairs is not None:
                    self.demonstration_pairs = with_pairs(self.demonstration_pairs, kept)
            super()._store_transition(replay_buffer, buffer_action, new_obs, reward, dones, infos)

        def train(self, gradient_steps: int, batch_size: int = 100) -> None:
            super().train(gradient_steps, batch_size)
            if self.demonstration_pairs is None or self.bc_weight <= 0:
                return
            import torch as th

            observations, actions = self.demonstration_pairs
            for _ in range(gradient_steps):
                index = th.randint(0, len(actions), (min(batch_size, len(actions)),))
                loss = self.bc_weight * ((self.actor(observations[index]) - actions[index]) ** 2).mean()
                self.actor.optimizer.zero_grad()
                loss.backward()
                self.actor.optimizer.step()

        def _excluded_save_params(self) -> list[str]:
            # A mixed buffer's class stays out of the zip too: the saved policy loads with the plain class.
            mixed = (["replay_buffer_class", "replay_buffer_kwargs"] if hasattr(self.replay_buffer, "demo_fraction")
                     else [])
            return [*super()._excluded_save_params(), "demonstration_pairs", "interventions", *mixed]

    WithBehaviourCloning.__name__ = WithBehaviourCloning.__qualname__ = f"{algorithm_class.__name__}WithBC"
    return WithBehaviourCloning
