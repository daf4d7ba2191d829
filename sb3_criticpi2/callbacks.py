"""Checkpoint and evaluation callbacks that act at the start of a rollout, after the update before it."""

from stable_baselines3.common.callbacks import CheckpointCallback, EvalCallback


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


class RolloutEvalCallback(EvalCallback):
    """
    SB3's :class:`~stable_baselines3.common.callbacks.EvalCallback`, evaluating at the start of a
    rollout (after the update of the steps before it) and once more at the end of training when an
    evaluation is still due.

    An off-policy algorithm calls ``on_step`` before the update that follows the rollout, so
    ``EvalCallback`` at step ``t`` scores the model trained on the data up to the previous update:
    with ``train_freq=250`` the evaluation at 250 steps sees untrained networks, and every evaluation
    lags a training round. Here the evaluation at step ``t`` sees the update of the steps up to ``t``
    (when ``train_freq`` divides ``eval_freq``; otherwise the first rollout start after ``t``, and
    ``evaluations.npz`` records the step it ran at). The last one, at the end of ``learn``, scores the
    final model. Every other behaviour (logging, ``evaluations.npz``, best model, child callbacks) is
    ``EvalCallback``'s; a child callback's request to stop ends training at the next env step.

    Arguments as :class:`~stable_baselines3.common.callbacks.EvalCallback`'s.
    """

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._evaluated_up_to = 0  # evaluations run, counted in multiples of eval_freq calls
        self._continue_training = True

    def _on_step(self) -> bool:
        return self._continue_training

    def _on_rollout_start(self) -> None:
        self._evaluate_if_due()

    def _on_training_end(self) -> None:
        self._evaluate_if_due()

    def _evaluate_if_due(self) -> None:
        if self.eval_freq <= 0 or self.n_calls // self.eval_freq <= self._evaluated_up_to:
            return
        self._evaluated_up_to = self.n_calls // self.eval_freq
        # EvalCallback._on_step evaluates when n_calls % eval_freq == 0: with eval_freq 1 it does now.
        eval_freq, self.eval_freq = self.eval_freq, 1
        try:
            self._continue_training = super()._on_step() and self._continue_training
        finally:
            self.eval_freq = eval_freq
