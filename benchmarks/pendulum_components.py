"""
Which learned part costs a trained Critic PI2 its Pendulum-v1 swing-ups: the planner of a saved model
plays the benchmark's evaluation episodes with each part in turn swapped for the truth, and every
episode is scored against the best controller's (``pendulum_optimum.py``).

The parts: the dynamics model (swapped for Pendulum-v1's transition), the reward head (its reward;
Pendulum never terminates) and the critic (the discounted problem's value on a grid, with the
model's own discount). The actor, the planner's settings and its seeded noise stay. The regret a swap
removes is what that part costs, on *hard* starts (whose best return is below ``--hard``: a swing-up
from near the bottom) and on the others. The learned critic is also read against that value: rank
correlation and mean error over the grid, near the bottom and near the top.

Example::

    python benchmarks/pendulum_components.py logs/suite/criticpi2/Pendulum-v1_1/Pendulum-v1.zip --seed 0 \
        --output benchmarks/results/pendulum_components.json
"""

import argparse
from collections.abc import Callable

import numpy as np
import pendulum_optimum as optimum  # this folder's script: the grids and the evaluation episodes
import torch as th
from planner_score_fidelity import spearman  # this folder's script: rank correlations
from stable_baselines3.common.evaluation import evaluate_policy

from sb3_criticpi2 import CriticPI2
from sb3_criticpi2.planner import plan
from sb3_criticpi2.policies import ValueCritic
from sb3_criticpi2.provenance import write_results

PARTS = ("dynamics", "reward", "critic")


def _true_step(obs: th.Tensor, action: th.Tensor) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
    """:return: Pendulum-v1's next angle, next angular velocity and reward for normalised actions, (N,) each."""
    theta = th.atan2(obs[:, 1], obs[:, 0])
    stepped = optimum.step(theta.double().numpy(), obs[:, 2].double().numpy(), 2.0 * action[:, 0].double().numpy())
    return tuple(th.as_tensor(x, dtype=obs.dtype) for x in stepped)


def true_dynamics(obs: th.Tensor, action: th.Tensor) -> th.Tensor:
    """:return: Pendulum-v1's next observation for normalised actions in [-1, 1], (N, 3)."""
    next_theta, next_omega, _ = _true_step(obs, action)
    return th.stack([th.cos(next_theta), th.sin(next_theta), next_omega], dim=-1)


def true_outcome(obs: th.Tensor, action: th.Tensor, next_obs: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
    """:return: Pendulum-v1's reward of the step and no termination, (N,) each."""
    return _true_step(obs, action)[2], th.zeros(obs.shape[0], dtype=th.bool)


def grid_value(grid: optimum.ValueGrid) -> Callable[[th.Tensor], th.Tensor]:
    """:return: the discounted problem's value as the planner's critic, (N, 3) -> (N,)."""

    def value(obs: th.Tensor) -> th.Tensor:
        theta = np.arctan2(obs[:, 1].double().numpy(), obs[:, 0].double().numpy())
        return th.as_tensor(grid.interpolate(0, theta, obs[:, 2].double().numpy()), dtype=obs.dtype)

    return value


def near_bottom(theta: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """:return: whether each state lies near the bottom, where the hard starts lie: ``|theta| > pi - 0.6``, ``|omega| < 2``."""
    return (np.abs(theta) > np.pi - 0.6) & (np.abs(omega) < 2.0)


def near_top(theta: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """:return: whether each state lies near the top, swung up: ``|theta| < 0.3``, ``|omega| < 1``."""
    return (np.abs(theta) < 0.3) & (np.abs(omega) < 1.0)


def critic_error(values: np.ndarray, grid: optimum.ValueGrid) -> dict[str, float]:
    """
    :param values: a critic's values on the grid's points, (n, n) over (angle, angular velocity)
    :param grid: the discounted optimum's values, with the critic's discount
    :return: the rank correlation with the truth over the grid and near the bottom (:func:`near_bottom`),
        and the mean error there and near the top (:func:`near_top`)
    """
    theta, omega = np.meshgrid(grid.thetas, grid.omegas, indexing="ij")  # (n, n) each
    true = grid.values[0]
    bottom, top = near_bottom(theta, omega), near_top(theta, omega)
    error = values - true
    return {
        "rank_correlation": spearman(values.ravel(), true.ravel()),
        "rank_correlation_bottom": spearman(values[bottom], true[bottom]),
        "error_bottom": float(error[bottom].mean()),
        "error_top": float(error[top].mean()),
    }


def grid_values(critic: ValueCritic, grid: optimum.ValueGrid) -> np.ndarray:
    """:return: the critic's bounded values on the grid's points, (n, n)."""
    theta, omega = np.meshgrid(grid.thetas, grid.omegas, indexing="ij")
    obs = th.as_tensor(np.stack([np.cos(theta), np.sin(theta), omega], axis=-1).reshape(-1, 3), dtype=th.float32)
    with th.no_grad():
        return critic.bounded(obs).numpy().reshape(theta.shape)


class SwappedPlanner:
    """
    A saved model's planner with some parts swapped for the truth, with SB3's ``predict`` signature.

    :param model: the trained model (learned reward)
    :param swap: the parts to swap (of :data:`PARTS`)
    :param grid: the discounted values the critic's swap reads
    :param value: another critic for the critic's swap instead, (N, 3) -> (N,)
    """

    def __init__(
        self,
        model: CriticPI2,
        swap: tuple[str, ...],
        grid: optimum.ValueGrid | None = None,
        value: Callable[[th.Tensor], th.Tensor] | None = None,
    ):
        if "critic" in swap and (grid is None) == (value is None):
            raise ValueError("SwappedPlanner: the critic's swap reads either a grid or a value function")
        self.policy = model.policy
        self.swap = swap
        self.value = value if grid is None else grid_value(grid)

    def predict(self, observation: np.ndarray, state=None, episode_start=None, deterministic: bool = True):
        """:return: the planned actions in the env's units, (n_envs, 1)."""
        policy = self.policy
        obs = th.as_tensor(observation, dtype=th.float32)
        generator = policy._eval_generator_for(obs.device).manual_seed(policy.planner_seed)
        with th.inference_mode():
            nets = policy.planning_networks()
            result = plan(
                obs,
                nets.actor,
                true_dynamics if "dynamics" in self.swap else nets.dynamics,
                true_outcome if "reward" in self.swap else policy.outcome,
                self.value if "critic" in self.swap else nets.value,
                policy.planner_config,
                policy.gamma,
                generator,
            )
            return policy.unscale_action_tensor(result.action).numpy(), None


def main() -> None:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("model", help="a saved Critic PI2 model of Pendulum-v1 (learned reward)")
    parser.add_argument("--seed", type=int, required=True, help="the benchmark seed whose evaluation episodes to play")
    parser.add_argument("--evaluations", type=int, nargs=2, default=[5, 20], help="first and last evaluation played")
    parser.add_argument("--eval-episodes", type=int, default=5)
    parser.add_argument("--n-eval-envs", type=int, default=5)
    parser.add_argument("--grid", type=int, default=201, help="grid points per axis (the best controller and the critic)")
    parser.add_argument("--hard", type=float, default=-170.0, help="starts whose best return is below this are hard")
    parser.add_argument("--output", default=None, help="write the results as JSON here")
    args = parser.parse_args()
    first, last = args.evaluations
    if not 1 <= first <= last:
        raise SystemExit(f"error: --evaluations must be 1 <= first <= last, got {first} {last}")
    th.set_num_threads(1)
    model = CriticPI2.load(args.model, device="cpu")
    if model.policy.reward_model is None:
        raise SystemExit("error: the model plans with a known reward; this swaps a learned one")

    shape = (last, args.eval_episodes, args.n_eval_envs)
    best = optimum.evaluation_returns(optimum.ValueGrid(args.grid), args.seed, *shape)[first - 1 :]  # (E, episodes)
    critic_grid = optimum.ValueGrid(args.grid, gamma=model.policy.gamma)
    critic = critic_error(grid_values(model.policy.critic, critic_grid), critic_grid)
    print(
        f"critic against the truth: rank correlation {critic['rank_correlation']:.2f}, near the bottom "
        f"{critic['rank_correlation_bottom']:.2f}; mean error near the bottom {critic['error_bottom']:.1f}, "
        f"near the top {critic['error_top']:.1f}",
        flush=True,
    )
    results = {}
    for swap in [(), *[(part,) for part in PARTS], PARTS]:
        env = optimum.evaluation_envs(args.seed, args.n_eval_envs)
        planner = SwappedPlanner(model, swap, critic_grid)
        returns = np.array(
            [
                evaluate_policy(planner, env, n_eval_episodes=args.eval_episodes, return_episode_rewards=True)[0]
                for _ in range(last)
            ]
        )[first - 1 :]  # (E, episodes)
        row = optimum.compare(best, returns, 0, -250.0, args.hard)  # every evaluation played counts
        name = "+".join(swap) or "learned"
        results[name] = {
            "mean": row["late_mean"],
            "below_-250": row["late_below_threshold"],
            "regret_hard_starts": row["late_regret_hard_starts"],
            "regret_other_starts": row["late_regret_other_starts"],
            "returns": returns.tolist(),
        }
        print(
            f"{name}: mean {row['late_mean']:.1f}, {row['late_below_threshold']} of {row['late_evaluations']} "
            f"evaluations below -250, regret per episode {row['late_regret_hard_starts']:.1f} on "
            f"{row['late_hard_starts']} hard starts, {row['late_regret_other_starts']:.1f} on the others",
            flush=True,
        )
    if args.output:
        write_results(args.output, {"args": vars(args), "best": best.tolist(), "critic": critic, "results": results})


if __name__ == "__main__":
    main()
