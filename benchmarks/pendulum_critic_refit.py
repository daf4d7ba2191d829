"""
Whether a Pendulum-v1 checkpoint's misses come from the critic's targets or from its fit: refit the
critic from scratch on the checkpoint's own replay data with n-step targets of other lengths, read
each critic against the discounted optimum's value, and replay one of the benchmark's evaluations
with it in the planner (the checkpoint's dynamics model, reward head, actor and planner otherwise).

Critics refit with other initial weights and batches agree with each other where the truth differs
from them: then the targets decide the values, not the fit. The run needs consistent checkpoints
and its replay buffer (``--save-freq``, ``--save-replay-buffer``; docs/harness.md); the refit reads
the checkpoint's first ``num_timesteps`` steps of that buffer, the data it was trained on. Before
the refits it reports what that data holds near the bottom: per ``--data-block`` steps, the episodes
that start there, those that swing up, and the steps spent there (``--data-only``: that report alone).

Example (seed 15 of the class defaults misses the evaluation at 4,500 steps; the benchmark passes the
last two flags to the zoo)::

    python -m sb3_criticpi2.benchmark --suite --algos criticpi2 --envs Pendulum-v1 --seeds 15 \
        --save-freq 500 --save-replay-buffer -f logs/refit
    python benchmarks/pendulum_critic_refit.py logs/refit/criticpi2/Pendulum-v1_1/rl_model_4500_steps.zip \
        --replay-buffer logs/refit/criticpi2/Pendulum-v1_1/replay_buffer.pkl --seed 15 --vtrace-steps 5 10 20
"""

import argparse

import numpy as np
import pendulum_optimum as optimum  # this folder's scripts: the grids, the evaluation episodes, the planner
import torch as th
from pendulum_components import SwappedPlanner, critic_error, grid_values, near_bottom, near_top
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.utils import polyak_update

from sb3_criticpi2 import CriticPI2
from sb3_criticpi2.expectile import expectile_loss
from sb3_criticpi2.policies import ValueCritic
from sb3_criticpi2.provenance import write_results
from sb3_criticpi2.vtrace import bootstrap_observations, nstep_targets


def load_checkpoint(path: str, replay_buffer: str) -> CriticPI2:
    """
    :param path: a saved Critic PI2 model of Pendulum-v1 with a learned reward and n-step critic targets
    :param replay_buffer: the run's replay buffer, saved at or after the checkpoint
    :return: the model, its buffer cut to the steps it was trained on
    """
    model = CriticPI2.load(path, device="cpu")
    if model.observation_space.shape != (3,) or model.action_space.shape != (1,):
        raise SystemExit(
            f"error: the model's observations {model.observation_space.shape} and actions {model.action_space.shape} "
            "are not Pendulum-v1's (3,) and (1,)"
        )
    if model.policy.reward_model is None:
        raise SystemExit("error: the model plans with a known reward; Pendulum-v1's benchmark runs learn it")
    if model.value_expansion > 0 or model.vtrace_target != "behaviour" or min(model.rho_bar, model.c_bar) < 1.0:
        raise SystemExit(
            "error: the model's critic learns other than n-step targets (value_expansion > 0, or V-trace with "
            "clipped ratios); this refits n-step targets only"
        )
    if model.recent_window is not None:
        raise SystemExit("error: the model samples a recent window (recent_window); this refits uniform batches only")
    model.load_replay_buffer(replay_buffer)
    buffer = model.replay_buffer
    steps = model.num_timesteps // buffer.n_envs
    if buffer.full:
        raise SystemExit("error: the replay buffer wrapped, so its first steps are gone; rerun with a larger buffer_size")
    if buffer.pos < steps:
        raise SystemExit(
            f"error: the replay buffer holds {buffer.pos} steps per env, fewer than the checkpoint's {steps}: "
            "it was saved before the checkpoint"
        )
    buffer.pos = steps  # sample_sequences draws from the first pos steps only
    return model


def refit_critic(model: CriticPI2, vtrace_steps: int, updates: int, seed: int) -> ValueCritic:
    """
    Train a critic of the model's architecture from new initial weights on its replay data, as
    ``CriticPI2.train`` does: batches of ``batch_size`` sequences, n-step targets (eq. 15 with every
    ratio 1) bootstrapping from a Polyak-averaged target critic, the model's loss, learning rate and τ.

    :param model: the checkpoint (:func:`load_checkpoint`)
    :param vtrace_steps: the targets' length n
    :param updates: gradient steps
    :param seed: seeds the initial weights and the batches
    :return: the critic (its value normaliser and bounds are the model's)
    """
    policy = model.policy
    th.manual_seed(seed)
    critic, target = (
        ValueCritic(
            model.observation_space.shape[0],
            policy.obs_normalizer,
            policy.value_bounds,
            policy.net_arch["critic"],
            policy.activation_fn,
        )
        for _ in range(2)
    )
    target.load_state_dict(critic.state_dict())
    target.requires_grad_(False)
    optimizer = th.optim.Adam(critic.parameters(), lr=policy.optimizer.param_groups[0]["lr"])
    buffer = model.replay_buffer
    buffer.rng = np.random.RandomState(seed)
    for _ in range(updates):
        seq = buffer.sample_sequences(model.batch_size, vtrace_steps, model._vec_normalize_env)
        with th.no_grad():
            bootstrap = target.bounded(bootstrap_observations(seq.next_observations.float(), seq.mask))  # (B,)
            targets = nstep_targets(bootstrap, seq.rewards, seq.terminations, seq.mask, model.gamma)  # (B,)
        loss = expectile_loss(critic(seq.observations[:, 0].float()), targets, model.critic_expectile)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        polyak_update(critic.parameters(), target.parameters(), model.tau)
    return critic


def swing_ups(model: CriticPI2) -> list[dict[str, int | bool]]:
    """
    The data the critic learns the bottom from: each episode of the checkpoint's replay data, whether it
    starts near the bottom, the steps it takes to reach the top, and its transitions near the bottom.

    :param model: the checkpoint (:func:`load_checkpoint`), one env
    :return: a row per episode, in the order collected: its first step, ``hard_start``, ``steps_to_top``
        (-1 where it never gets there) and ``bottom_steps``
    """
    buffer = model.replay_buffer
    if buffer.n_envs != 1:
        raise SystemExit(f"error: the replay buffer holds {buffer.n_envs} envs' steps; this reads one env's")
    obs = buffer.observations[: buffer.pos, 0]  # (T, 3): cos, sin, omega
    theta, omega = np.arctan2(obs[:, 1], obs[:, 0]), obs[:, 2]  # (T,) each
    bottom, top = near_bottom(theta, omega), near_top(theta, omega)
    ends = np.flatnonzero((buffer.dones[: buffer.pos, 0] + buffer.timeouts[: buffer.pos, 0]) > 0)
    rows = []
    for start, end in zip(np.r_[0, ends + 1], np.r_[ends, buffer.pos - 1], strict=True):
        if start > end:  # the buffer ends with an episode's last step
            continue
        reached = np.flatnonzero(top[start : end + 1])
        rows.append(
            {
                "start": int(start),
                "hard_start": bool(bottom[start]),
                "steps_to_top": int(reached[0]) if len(reached) else -1,
                "bottom_steps": int(bottom[start : end + 1].sum()),
            }
        )
    return rows


def swing_up_summary(rows: list[dict[str, int | bool]], block: int) -> list[dict[str, int]]:
    """
    :param rows: :func:`swing_ups`'s episodes
    :param block: env steps per line, by each episode's first step
    :return: per block: its first step, episodes, hard starts, hard starts that reach the top, and
        transitions near the bottom, all and in episodes that reach the top
    """
    lines = []
    for first in range(0, rows[-1]["start"] + 1 if rows else 0, block):
        inside = [r for r in rows if first <= r["start"] < first + block]
        hard = [r for r in inside if r["hard_start"]]
        lines.append(
            {
                "first_step": first,
                "episodes": len(inside),
                "hard_starts": len(hard),
                "hard_starts_swung_up": sum(r["steps_to_top"] >= 0 for r in hard),
                "bottom_steps": sum(r["bottom_steps"] for r in inside),
                "bottom_steps_swung_up": sum(r["bottom_steps"] for r in inside if r["steps_to_top"] >= 0),
            }
        )
    return lines


class Still:
    """Zero torque, with SB3's ``predict`` signature: it plays the evaluations before the one replayed."""

    def predict(self, observation: np.ndarray, state=None, episode_start=None, deterministic: bool = True):
        """:return: zero actions, (n_envs, 1)."""
        return np.zeros((len(observation), 1), dtype=np.float32), None


def play_evaluation(planner: SwappedPlanner, seed: int, evaluation: int, episodes: int, n_envs: int) -> np.ndarray:
    """:return: the episode returns of the benchmark's evaluation number ``evaluation`` (from 1) of ``seed``, (episodes,)."""
    env = optimum.evaluation_envs(seed, n_envs)
    # The evaluations before it draw the starts of the ones after. Every episode lasts 200 steps, so the
    # starts do not depend on the actions: zero torque draws them quickly.
    for _ in range(evaluation - 1):
        evaluate_policy(Still(), env, n_eval_episodes=episodes)
    return np.array(evaluate_policy(planner, env, n_eval_episodes=episodes, return_episode_rewards=True)[0])


def main() -> None:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("model", help="a consistent checkpoint of a Pendulum-v1 run (--save-freq)")
    parser.add_argument("--replay-buffer", required=True, help="the run's replay_buffer.pkl (--save-replay-buffer)")
    parser.add_argument("--seed", type=int, required=True, help="the benchmark seed whose evaluation episodes to play")
    parser.add_argument("--eval-freq", type=int, default=500, help="the run's evaluation interval (the suite's)")
    parser.add_argument("--eval-episodes", type=int, default=5)
    parser.add_argument("--n-eval-envs", type=int, default=5)
    parser.add_argument("--vtrace-steps", type=int, nargs="+", default=[5, 10, 20], help="target lengths to refit with")
    parser.add_argument("--fits", type=int, default=1, help="critics per length, each from other weights and batches")
    parser.add_argument("--updates", type=int, default=3000, help="gradient steps per critic")
    parser.add_argument("--grid", type=int, default=101, help="grid points per axis of the discounted optimum")
    parser.add_argument("--data-block", type=int, default=1000, help="env steps per line of the data's swing-ups")
    parser.add_argument("--data-only", action="store_true", help="report the data's swing-ups, refit nothing")
    parser.add_argument("--output", default=None, help="write the results as JSON here")
    args = parser.parse_args()
    if min(args.vtrace_steps) < 1 or args.fits < 1 or args.updates < 1 or args.data_block < 1:
        raise SystemExit("error: --vtrace-steps, --fits, --updates and --data-block must be positive")
    th.set_num_threads(1)
    model = load_checkpoint(args.model, args.replay_buffer)
    evaluation = model.num_timesteps // args.eval_freq
    if evaluation < 1 or evaluation * args.eval_freq != model.num_timesteps:
        raise SystemExit(f"error: the checkpoint's {model.num_timesteps} steps are not an evaluation step of --eval-freq")
    episodes = swing_ups(model)
    data = swing_up_summary(episodes, args.data_block)
    for line in data:
        print(
            f"data, steps {line['first_step']:,}-{line['first_step'] + args.data_block:,}: {line['episodes']} episodes, "
            f"{line['hard_starts']} starting near the bottom, {line['hard_starts_swung_up']} of them swung up; "
            f"{line['bottom_steps']} steps near the bottom, {line['bottom_steps_swung_up']} in episodes that swung up"
        )
    if args.data_only:
        if args.output:
            write_results(args.output, {"args": vars(args), "steps": model.num_timesteps, "data": data})
        return
    grid = optimum.ValueGrid(args.grid, gamma=model.gamma)
    critics = {"learned": model.policy.critic}
    for n in args.vtrace_steps:
        for fit in range(args.fits):
            critics[f"n={n} fit {fit}"] = refit_critic(model, n, args.updates, seed=fit)
    results = {}
    for name, critic in critics.items():
        row = critic_error(grid_values(critic, grid), grid)
        planner = SwappedPlanner(model, ("critic",), value=critic.bounded)
        returns = play_evaluation(planner, args.seed, evaluation, args.eval_episodes, args.n_eval_envs)
        results[name] = {**row, "mean": float(returns.mean()), "returns": returns.tolist()}
        episodes = ", ".join(f"{r:.0f}" for r in returns)
        print(
            f"{name}: evaluation at {model.num_timesteps} steps {returns.mean():.1f} ({episodes}); rank correlation "
            f"with the truth {row['rank_correlation']:.2f}, near the bottom {row['rank_correlation_bottom']:.2f}; "
            f"error near the bottom {row['error_bottom']:.1f}, near the top {row['error_top']:.1f}",
            flush=True,
        )
    if args.output:
        write_results(args.output, {"args": vars(args), "steps": model.num_timesteps, "data": data, "results": results})


if __name__ == "__main__":
    main()
