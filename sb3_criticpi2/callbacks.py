"""A checkpoint callback whose checkpoints resume exactly."""

from stable_baselines3.common.callbacks import CheckpointCallback


class RolloutCheckpointCallback(CheckpointCallback):
    """
    SB3's :class:`~stable_baselines3.common.callbacks.CheckpointCallback`, saving at the start of a
    rollout (after the previous update) instead of inside an env step.

    An off-policy algorithm calls ``on_step`` after ``env.step`` but before the transition is stored
    and before the update that follows the rollout, so a checkpoint taken there misses one transition
    and one update. Taken at the start of a rollout, model, replay buffer (with its sampling
    generator) and planner generator are a consistent state: loading them and calling
    ``learn(reset_num_timesteps=False)`` repeats the uninterrupted run exactly when the env restarts
    where it was (at an episode boundary of an env with a reproducible reset); otherwise the resumed
    run differs only by the fresh episode SB3 starts on load.

    :param save_freq: save at the first rollout start after every ``save_freq`` calls (env steps of the VecEnv)
    :param save_path: folder of the checkpoints
    :param name_prefix: prefix of the checkpoint files
    :param save_replay_buffer: save the replay buffer too
    :param save_vecnormalize: save the ``VecNormalize`` statistics too
    :param verbose: 0 no output, 2 a line per file saved
    """

    def __init__(
        self,
        save_freq: int,
        save_path: str,
        name_prefix: str = "rl_model",
        save_replay_buffer: bool = False,
        save_vecnormalize: bool = False,
        verbose: int = 0,
    ):
        super().__init__(save_freq, save_path, name_prefix, save_replay_buffer, save_vecnormalize, verbose)
        self._saved_up_to = 0

    def _on_step(self) -> bool:
        return True

    def _on_rollout_start(self) -> None:
        if self.n_calls // self.save_freq <= self._saved_up_to:
            return
        self._saved_up_to = self.n_calls // self.save_freq
        model_path = self._checkpoint_path(extension="zip")
        self.model.save(model_path)
        if self.verbose >= 2:
            print(f"Saving model checkpoint to {model_path}")
        if self.save_replay_buffer and getattr(self.model, "replay_buffer", None) is not None:
            replay_buffer_path = self._checkpoint_path("replay_buffer_", extension="pkl")
            self.model.save_replay_buffer(replay_buffer_path)  # type: ignore[attr-defined]
            if self.verbose >= 2:
                print(f"Saving model replay buffer checkpoint to {replay_buffer_path}")
        vec_normalize = self.model.get_vec_normalize_env()
        if self.save_vecnormalize and vec_normalize is not None:
            vec_normalize_path = self._checkpoint_path("vecnormalize_", extension="pkl")
            vec_normalize.save(vec_normalize_path)
            if self.verbose >= 2:
                print(f"Saving model VecNormalize to {vec_normalize_path}")
