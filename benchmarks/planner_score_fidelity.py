"""
How well a trained Critic PI2's planner scores tell its candidates apart, against the true returns of a MuJoCo env.

Along deterministic evaluation episodes of a saved model, at every ``--every``-th state, the
planner's first-iteration candidates are drawn as the planner draws them (the actor's action plus
``init_std`` noise, clipped). Each candidate is scored twice:

- by the planner: the imagined reward sum ``sum_{j<H} gamma^j r_j`` through the learned model and
  reward, plus the bootstrap ``gamma^H V(s_H)`` (eq. 13);
- in the env: its state restored from the episode (qpos, qvel), the candidate executed, then the
  actor's mean actions for ``H - 1`` steps (the true reward sum) and ``--tail`` more steps (the true
  continuation, discounted, in place of ``V``).

The same candidates are also scored at other horizons (``--horizons``), with the critic, with the
target critic, without a bootstrap, and with lambda-returns that read the critic at every imagined
state (``--lambdas``), which says what a longer, critic-free or lambda-return plan could rank.

Per state, the Spearman correlation between planner and true scores says whether the planner can
rank its candidates at all; the same correlation of each part (reward sum and bootstrap) says which
part carries or spoils the ranking, and the spread of each part across the candidates says which
part dominates the score. The regret is the true score of the best candidate minus that of the one
the planner ranks first.

Example::

    python benchmarks/planner_score_fidelity.py logs/suite/criticpi2/HalfCheetah-v5_1/HalfCheetah-v5.zip \\
        --env HalfCheetah-v5 --output benchmarks/results/planner_score_fidelity_halfcheetah.json
"""

import argparse

import gymnasium as gym
import numpy as np
import torch as th

from sb3_criticpi2 import CriticPI2
from sb3_criticpi2.planner import imagine_returns
from sb3_criticpi2.provenance import write_results


def ranks(x: np.ndarray) -> np.ndarray:
    """:return: the ranks of a sample, ties sharing their mean rank, (N,)."""
    rank = np.empty(len(x))
    rank[np.argsort(x, kind="stable")] = np.arange(len(x))
    _, tie, count = np.unique(x, return_inverse=True, return_counts=True)
    return (np.bincount(tie, weights=rank) / count)[tie]


def spearman(x: np.ndarray, y: np.ndarray) -> float:
    """:return: Spearman's rank correlation of two samples, (N,) each (NaN where either is constant)."""
    if np.ptp(x) == 0 or np.ptp(y) == 0:
        return float("nan")
    return float(np.corrcoef(ranks(x), ranks(y))[0, 1])


def lambda_scores(obs: th.Tensor, first: th.Tensor, policy, horizon: int, gamma: float, lam: float) -> np.ndarray:
    """
    Candidates scored with the lambda-return of the imagined trajectory: the n-step scores
    ``G_j = sum_{i<j} gamma^i r_i + gamma^j V(s_j)`` of every ``j = 1..H``, weighted
    ``(1 - lam) lam^(j-1)`` and ``lam^(H-1)`` for ``j = H``, so the critic is read at every imagined state.

    :param obs: (1, obs_dim)
    :param first: first actions, (K, A)
    :return: scores, (K,)
    """
    state = obs.expand(first.shape[0], -1)
    discount, alive, reward_sum = 1.0, th.ones(first.shape[0]), th.zeros(first.shape[0])
    weights = [(1 - lam) * lam ** (j - 1) for j in range(1, horizon)] + [lam ** (horizon - 1)]
    total = th.zeros(first.shape[0])
    for j in range(horizon):
        action = first if j == 0 else policy.actor(state)
        next_state = policy.dynamics(state, action)
        reward, terminated = policy.outcome(state, action, next_state)
        reward_sum = reward_sum + discount * alive * reward
        alive = alive * (~terminated).float()
        discount *= gamma
        total = total + weights[j] * (reward_sum + discount * alive * policy.critic.bounded(next_state))
        state = next_state
    return total.numpy()


def true_scores(
    env_id: str, snapshot: tuple[np.ndarray, np.ndarray], first: np.ndarray, model: CriticPI2, horizon: int, tail: int
) -> tuple[np.ndarray, np.ndarray]:
    """
    :param snapshot: (qpos, qvel) of the state
    :param first: candidate first actions, normalised, (K, A)
    :return: the true reward sums of the ``horizon`` steps and the discounted continuation after them, (K,) each
    """
    gamma = model.gamma
    envs = [gym.make(env_id) for _ in first]
    for env in envs:
        env.reset(seed=0)
        env.unwrapped.set_state(*snapshot)
    alive = np.ones(len(envs), dtype=bool)
    reward_sum = np.zeros(len(envs))
    continuation = np.zeros(len(envs))
    obs = None
    for j in range(horizon + tail):
        if j == 0:
            actions = first
        else:
            with th.inference_mode():
                actions = model.policy.actor(th.as_tensor(obs, dtype=th.float32)).numpy()
        out = []
        for i, env in enumerate(envs):
            if not alive[i]:
                out.append(np.zeros(env.observation_space.shape))
                continue
            o, r, term, _, _ = env.step(model.policy.unscale_action(actions[i : i + 1])[0])
            if j < horizon:
                reward_sum[i] += gamma**j * r
            else:
                continuation[i] += gamma**j * r
            alive[i] = not term
            out.append(o)
        obs = np.stack(out).astype(np.float32)
    for env in envs:
        env.close()
    return reward_sum, continuation


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("model", help="a saved CriticPI2 model (.zip)")
    parser.add_argument("--env", required=True, help="its MuJoCo env id")
    parser.add_argument("--episodes", type=int, default=2)
    parser.add_argument("--every", type=int, default=50, help="env steps between scored states")
    parser.add_argument("--tail", type=int, default=200, help="actor steps after the horizon for the true continuation")
    parser.add_argument("--horizons", type=int, nargs="+", default=[1, 3, 10, 20], help="planner horizons to rank with too")
    parser.add_argument("--lambdas", type=float, nargs="*", default=[0.5, 0.9], help="lambda-return scores to rank with too")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--output", default=None)
    args = parser.parse_args()
    th.set_num_threads(1)

    model = CriticPI2.load(args.model, device="cpu")
    policy, config = model.policy, model.policy.planner_config
    gen = th.Generator().manual_seed(args.seed)
    env = gym.make(args.env)
    rows = []
    for episode in range(args.episodes):
        obs, _ = env.reset(seed=args.seed + episode)
        for t in range(env.spec.max_episode_steps):
            if t % args.every == 0:
                data = env.unwrapped.data
                snapshot = (data.qpos.copy(), data.qvel.copy())
                obs_t = th.as_tensor(obs, dtype=th.float32)[None]  # (1, obs_dim)
                with th.inference_mode():
                    mean = policy.actor(obs_t)  # (1, A)
                    noise = th.randn(config.n_samples, mean.shape[-1], generator=gen)
                    noise[0] = 0.0  # the actor's own action is a candidate, as in the planner
                    first = (mean + config.init_std * noise).clamp(-1.0, 1.0)  # (K, A)
                    candidates = first[None, :, None, :]  # (1, K, 1, A)
                    args_ = (obs_t, candidates, policy.actor, policy.dynamics, policy.outcome)
                    model_rewards = imagine_returns(*args_, None, config.horizon, model.gamma)[0].numpy()
                    model_total = imagine_returns(*args_, policy.critic.bounded, config.horizon, model.gamma)[0].numpy()
                    # Other horizons, through the same model, and the target critic's bootstrap (a smoother V).
                    variants = {}
                    for horizon in args.horizons:
                        for name, value in (
                            ("V", policy.critic.bounded),
                            ("target_V", policy.critic_target.bounded),
                            ("no_V", None),
                        ):
                            score = imagine_returns(*args_, value, horizon, model.gamma)[0].numpy()
                            variants[f"H{horizon}_{name}"] = score
                        for lam in args.lambdas:
                            variants[f"H{horizon}_lambda{lam}"] = lambda_scores(
                                obs_t, first, policy, horizon, model.gamma, lam
                            )
                true_rewards, true_continuation = true_scores(
                    args.env, snapshot, first.numpy(), model, config.horizon, args.tail
                )
                true_total = true_rewards + true_continuation
                model_bootstrap = model_total - model_rewards
                rows.append(
                    dict(
                        episode=episode,
                        t=t,
                        **{f"rank_{k}": spearman(v, true_total) for k, v in variants.items()},
                        **{f"regret_{k}": float(true_total.max() - true_total[v.argmax()]) for k, v in variants.items()},
                        rank_total=spearman(model_total, true_total),
                        rank_rewards=spearman(model_rewards, true_rewards),
                        rank_bootstrap=spearman(model_bootstrap, true_continuation),
                        rank_true_rewards_vs_total=spearman(true_rewards, true_total),
                        spread_model_rewards=float(model_rewards.std()),
                        spread_model_bootstrap=float(model_bootstrap.std()),
                        spread_true_rewards=float(true_rewards.std()),
                        spread_true_continuation=float(true_continuation.std()),
                        regret=float(true_total.max() - true_total[model_total.argmax()]),
                        gain_over_actor=float(true_total[model_total.argmax()] - true_total[0]),
                        best_gain_over_actor=float(true_total.max() - true_total[0]),
                    )
                )
            with th.inference_mode():
                action = policy.plan(th.as_tensor(obs, dtype=th.float32)[None], deterministic=True).action.numpy()
            obs, _, term, trunc, _ = env.step(policy.unscale_action(action)[0])
            if term or trunc:
                break
    keys = [k for k in rows[0] if k not in ("episode", "t")]
    summary = {k: float(np.nanmedian([r[k] for r in rows])) for k in keys}
    print(
        f"{args.model}: {len(rows)} states, K = {config.n_samples}, H = {config.horizon}, tail {args.tail}; "
        "medians over states:"
    )
    for k, v in summary.items():
        print(f"  {k}: {v:.3f}")
    if args.output:
        write_results(
            args.output, {"model": args.model, "env": args.env, "tail": args.tail, "summary": summary, "states": rows}
        )


if __name__ == "__main__":
    main()
