"""Checkpoint selection (a lever, ``policy.selection``): keep the actor the reward model scores best on
deterministic episodes of their own, as SB3's EvalCallback does. The simulator's ground truth is recorded, never
used to choose."""

from __future__ import annotations

class CheckpointSelection:
    """Score the actor every ``selection['every']`` training steps (and at the end) on deterministic episodes in
    an env of its own, and keep the best checkpoint: the highest rate of episodes the reward model ended, ties to
    the later one. The simulator's ground truth of those episodes is recorded, never used to choose. The training
    itself is untouched: predict is deterministic and the scoring env has its own seeds. The env is built by
    ``make_env`` when the first checkpoint is scored (a budget that passes none builds nothing)."""

    def __init__(self, model, make_env, selection: dict, offset: int = 0) -> None:
        self.model, self.make_env, self.env, self.offset = model, make_env, None, offset
        self.every, self.episodes, self.seed = selection["every"], selection["episodes"], selection["seed"]
        self.next_step = self.every * (offset // self.every + 1)
        self.checkpoints: list[dict] = []
        self.best: tuple[float, dict] | None = None

    def score(self, step: int) -> None:
        """Play the scoring episodes with the current actor; keep its weights if it is the best so far."""
        from pepperlift.rl.evaluation import evaluate, summarize

        if self.env is None:
            self.env = self.make_env()
        figures = summarize(evaluate(self.model, self.env, 1, self.seed, self.episodes))
        rate = figures["predicted_success_rate"]
        self.checkpoints.append({"step": step, "predicted_success_rate": rate, "avg_reward": figures["avg_reward"],
                                 "gt_success_rate": figures["gt_success_rate"]})
        if self.best is None or rate >= self.best[0]:
            state = {k: v.detach().clone() for k, v in self.model.policy.state_dict().items()}
            self.best = (rate, {"step": step, "state": state})

    def callback(self):
        """The SB3 callback that scores each checkpoint as training passes it (at the start of a rollout, when the
        actor has been updated on every transition collected so far)."""
        from stable_baselines3.common.callbacks import BaseCallback

        selection = self

        class _Select(BaseCallback):
            def _on_rollout_start(self) -> None:  # after SB3's updates on every step so far
                step = selection.offset + self.num_timesteps
                if step >= selection.next_step:
                    selection.score(step)
                    selection.next_step += selection.every * ((step - selection.next_step) // selection.every + 1)

            def _on_step(self) -> bool:
                return True

        return _Select()

    def finish(self) -> dict:
        """Score the last actor (unless just scored), load the best checkpoint into the model; return the record.
        A budget that passed no checkpoint has one candidate, the last actor: it is kept unscored."""
        last = self.offset + int(self.model.num_timesteps)
        if not self.checkpoints:
            return {"every": self.every, "episodes": self.episodes, "seed": self.seed, "chosen_step": last,
                    "chosen_predicted_success_rate": None, "checkpoints": []}
        if self.checkpoints[-1]["step"] != last:
            self.score(last)
        rate, best = self.best
        self.model.policy.load_state_dict(best["state"])
        return {"every": self.every, "episodes": self.episodes, "seed": self.seed, "chosen_step": best["step"],
                "chosen_predicted_success_rate": rate, "checkpoints": self.checkpoints}

    def close(self) -> None:
        """Close the scoring env if one was built."""
        if self.env is not None:
            self.env.close()
            self.env = None
