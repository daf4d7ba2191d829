"""
What ``bf16_planning`` costs in quality: float32 against bfloat16 hidden-GEMM inputs on trained models.

For each saved Critic PI2 model:

1. Actions: 16 envs run with the float32 planner (``deterministic=False``); at every step both
   precisions plan the same batch from the same generator state. Reported: the largest action
   difference per env (in the normalised box), against a float32 plan from a fresh noise draw
   (the planner's own spread), and the regret of each pick as the float32 model scores it
   (eq. 13: the n-step return plus ``gamma^n V``).
2. Returns: deterministic evaluations of ``--episodes`` episodes on ``--eval-envs`` envs (5, as
   ``sample_efficiency.py`` evaluates) for several planner seeds and eval-env seeds, in both
   precisions: a fragile model shows up as spread across the draws in both.

On a CPU without AMX the default planner is float32, so both columns time and plan alike.

Example::

    python benchmarks/bf16_planning_quality.py --env InvertedDoublePendulum-v5 --models idp_seed1_10000.zip
"""

import argparse
from pathlib import Path

import numpy as np
import torch as th
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy

from sb3_criticpi2 import CriticPI2
from sb3_criticpi2.planner import imagine_returns
from sb3_criticpi2.provenance import write_results


def compare_actions(model: CriticPI2, env_id: str, n_envs: int, n_steps: int, seed: int) -> dict:
    """:return: action differences and regrets of bfloat16 and of a fresh float32 draw against float32."""
    policy = model.policy
    venv = make_vec_env(env_id, n_envs=n_envs, seed=seed)
    obs = venv.reset()
    fresh = th.Generator().manual_seed(seed + 1)
    diff_bf16, diff_fresh, regret_bf16, regret_fresh, scores = [], [], [], [], []
    for _ in range(n_steps):
        x = th.as_tensor(obs, dtype=th.float32)  # (n_envs, obs_dim)
        state = policy.generator.get_state()
        policy.bf16_planning = False  # the planning networks are rebuilt at the next plan
        exact = policy.plan(x).action  # (n_envs, act_dim), advances the generator
        after = policy.generator.get_state()
        policy.generator.set_state(state)
        policy.bf16_planning = True
        rounded = policy.plan(x).action
        policy.bf16_planning = False
        policy.generator.set_state(fresh.get_state())
        other = policy.plan(x).action
        fresh.set_state(policy.generator.get_state())
        policy.generator.set_state(after)
        with th.inference_mode():
            nets = policy.planning_networks()
            candidates = th.stack([exact, rounded, other], dim=1).unsqueeze(2)  # (n_envs, 3, 1, act_dim)
            horizon = policy.planner_config.horizon
            score = imagine_returns(
                x, candidates, nets.actor, nets.dynamics, policy.outcome, nets.value, horizon, policy.gamma
            )  # (n_envs, 3), float32 model
        diff_bf16.append((exact - rounded).abs().amax(dim=1).numpy())
        diff_fresh.append((exact - other).abs().amax(dim=1).numpy())
        regret_bf16.append((score[:, 0] - score[:, 1]).numpy())
        regret_fresh.append((score[:, 0] - score[:, 2]).numpy())
        scores.append(score[:, 0].numpy())
        obs, *_ = venv.step(policy.unscale_action_tensor(exact).numpy())
    stats = {}
    for name, values in dict(
        action_diff_bf16=diff_bf16, action_diff_fresh_draw=diff_fresh, regret_bf16=regret_bf16, regret_fresh_draw=regret_fresh
    ).items():
        v = np.concatenate(values)
        stats[name] = dict(median=float(np.median(v)), mean=float(v.mean()), p90=float(np.percentile(v, 90)))
    stats["score_median"] = float(np.median(np.concatenate(scores)))
    return stats


def evaluations(model: CriticPI2, env_id: str, n_envs: int, episodes: int, draws: int) -> dict[str, list[float]]:
    """:return: mean returns per draw (planner seed k, eval-env seed 10,000 + k), per precision."""
    out = {}
    for bf16 in (False, True):
        model.policy.bf16_planning = bf16
        returns = []
        for k in range(draws):
            model.policy.planner_seed = k  # the noise that deterministic=True restarts from
            mean, _ = evaluate_policy(
                model, make_vec_env(env_id, n_envs=n_envs, seed=10_000 + k), n_eval_episodes=episodes, deterministic=True
            )
            returns.append(float(mean))
        out["bf16" if bf16 else "float32"] = returns
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", required=True)
    parser.add_argument("--models", nargs="+", required=True, help="saved CriticPI2 zips trained on --env")
    parser.add_argument("--n-envs", type=int, default=16, help="envs planned in one call for the action comparison")
    parser.add_argument("--steps", type=int, default=150, help="steps of the action comparison")
    parser.add_argument("--eval-envs", type=int, default=5)
    parser.add_argument("--episodes", type=int, default=5)
    parser.add_argument("--draws", type=int, default=4, help="evaluations per precision (planner and env seeds 0..draws-1)")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--output", default=None, help="write the results as JSON here")
    args = parser.parse_args()
    th.set_num_threads(args.threads)
    for path in args.models:
        if not Path(path).exists():
            raise FileNotFoundError(f"no saved model at {path}")
    results = {}
    for path in args.models:
        model = CriticPI2.load(path, device="cpu")
        row = dict(actions=compare_actions(model, args.env, args.n_envs, args.steps, seed=123))
        row["evaluations"] = evaluations(model, args.env, args.eval_envs, args.episodes, args.draws)
        results[path] = row
        a = row["actions"]
        print(
            f"{path}: |a_fp32 - a_bf16| median {a['action_diff_bf16']['median']:.1e} (p90 {a['action_diff_bf16']['p90']:.1e}),"
            f" fresh draw {a['action_diff_fresh_draw']['median']:.1e} (p90 {a['action_diff_fresh_draw']['p90']:.1e});"
            f" regret bf16 {a['regret_bf16']['mean']:.3f} (p90 {a['regret_bf16']['p90']:.3f}),"
            f" fresh draw {a['regret_fresh_draw']['mean']:.3f}; scores ~{a['score_median']:.1f}"
        )
        e = row["evaluations"]
        print(f"  returns float32 {[round(r) for r in e['float32']]}, bf16 {[round(r) for r in e['bf16']]}", flush=True)
    if args.output:
        write_results(args.output, dict(env=args.env, n_envs=args.n_envs, steps=args.steps, results=results))


if __name__ == "__main__":
    main()
