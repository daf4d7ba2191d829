"""
What the best controller scores on the harness's own Pendulum-v1 evaluations: a dynamic-programming
controller on the true dynamics, played on the very episodes the benchmark's evaluations run.

The benchmark's evaluation envs of seed ``s`` (5 by default, one episode each per evaluation) are
seeded with ``s``, ``s + 1``, ... once, so the starts of its k-th evaluation are the same for every
algorithm and every run of that seed, and seeds ``s`` and ``s + 1`` share four of their five envs.
Whether a bar such as "from 2,500 steps on, every evaluation of every seed scores >= -250" can be met depends on
those starts: this plays a near-optimal controller through the same ``make_vec_env`` and
``evaluate_policy`` calls (``rl_zoo3``'s ``ExperimentManager`` and SB3's ``EvalCallback``) and reports
its score at each evaluation, and, given benchmark folders, each run's gap to it, episode by episode.

The controller: finite-horizon dynamic programming over the episode's 200 steps on a periodic grid of
angle x angular velocity (bilinear interpolation of the value between grid points), then, in the
real env, the action of a finer set that maximises reward plus the next step's interpolated value.
Its returns are achievable by construction; the grid's error makes them a lower bound on the optimum,
and ``--grids`` runs more than one resolution to show how close they have come. ``--discounts`` also
plays the greedy policies of the discounted problems (value iteration): the best a planner that
maximises a discounted return, as Critic PI2 does, can score on the undiscounted episode.

Example::

    python benchmarks/pendulum_optimum.py --seeds 0 1 2 3 4 5 6 7 8 9 --grids 201 401 \
        --discounts 0.975 0.99 --runs logs/suite \
        --output benchmarks/results/pendulum_optimum.json
"""

import argparse
import re
from pathlib import Path

import gymnasium as gym
import numpy as np
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.vec_env import VecEnv

from sb3_criticpi2.provenance import write_results

# Pendulum-v1's constants (gymnasium/envs/classic_control/pendulum.py).
G, M, L, DT = 10.0, 1.0, 1.0, 0.05
MAX_SPEED, MAX_TORQUE = 8.0, 2.0


def angle_normalize(theta: np.ndarray) -> np.ndarray:
    """:return: ``theta`` wrapped to [-pi, pi)."""
    return ((theta + np.pi) % (2 * np.pi)) - np.pi


def step(theta: np.ndarray, omega: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    Pendulum-v1's transition, broadcast over any shapes.

    :return: next angle, next angular velocity and the reward of the step
    """
    u = np.clip(u, -MAX_TORQUE, MAX_TORQUE)
    reward = -(angle_normalize(theta) ** 2 + 0.1 * omega**2 + 0.001 * u**2)
    omega_next = np.clip(omega + (3 * G / (2 * L) * np.sin(theta) + 3.0 / (M * L**2) * u) * DT, -MAX_SPEED, MAX_SPEED)
    return theta + omega_next * DT, omega_next, reward


class ValueGrid:
    """
    Values on an angle x angular-velocity grid: ``V_t`` of the finite-horizon problem (the episode's
    undiscounted return), or with ``gamma`` the stationary ``V`` of the discounted one (value iteration).

    :param size: grid points per axis (angle periodic over [-pi, pi), velocity over [-8, 8])
    :param horizon: the episode's steps
    :param n_actions: actions tried per grid point in the backward pass
    :param gamma: a discount: solve the discounted problem instead, whose greedy policy is the best a
        planner maximising that discounted return can do
    """

    def __init__(self, size: int, horizon: int = 200, n_actions: int = 41, gamma: float | None = None):
        self.size = size
        self.gamma = 1.0 if gamma is None else gamma
        self.thetas = np.linspace(-np.pi, np.pi, size, endpoint=False)  # (n,)
        self.omegas = np.linspace(-MAX_SPEED, MAX_SPEED, size)  # (n,)
        actions = np.linspace(-MAX_TORQUE, MAX_TORQUE, n_actions)  # (A,)
        theta, omega, u = np.meshgrid(self.thetas, self.omegas, actions, indexing="ij")  # (n, n, A) each
        next_theta, next_omega, reward = step(theta, omega, u)
        if gamma is None:
            self.values = np.zeros((horizon + 1, size, size))  # (T + 1, n, n): V_T = 0
            for t in range(horizon - 1, -1, -1):
                self.values[t] = (reward + self.interpolate(t + 1, next_theta, next_omega)).max(axis=-1)
        else:
            self.values = np.zeros((1, size, size))  # (1, n, n): V, the same at every step
            for _ in range(20_000):
                new = (reward + gamma * self.interpolate(0, next_theta, next_omega)).max(axis=-1)
                change = np.abs(new - self.values[0]).max()
                self.values[0] = new
                if change < 1e-3:  # of values in the hundreds: the greedy policy has long settled
                    break

    def next_value(self, t: int, theta: np.ndarray, omega: np.ndarray) -> np.ndarray:
        """:return: what a step to ``(theta, omega)`` at step ``t`` adds: ``V_{t+1}``, or ``gamma V``."""
        return self.gamma * self.interpolate(min(t + 1, len(self.values) - 1), theta, omega)

    def interpolate(self, t: int, theta: np.ndarray, omega: np.ndarray) -> np.ndarray:
        """:return: ``V_t`` at any angles and velocities (bilinear; periodic in the angle)."""
        d_theta = 2 * np.pi / self.size
        x = (angle_normalize(theta) + np.pi) / d_theta  # grid units, [0, n)
        y = (np.clip(omega, -MAX_SPEED, MAX_SPEED) + MAX_SPEED) / (2 * MAX_SPEED) * (self.size - 1)
        x0 = np.floor(x).astype(int)
        y0 = np.minimum(np.floor(y).astype(int), self.size - 2)
        fx, fy = x - x0, y - y0
        x0 %= self.size
        x1 = (x0 + 1) % self.size
        v = self.values[t]
        return (
            (1 - fx) * (1 - fy) * v[x0, y0]
            + fx * (1 - fy) * v[x1, y0]
            + (1 - fx) * fy * v[x0, y0 + 1]
            + fx * fy * v[x1, y0 + 1]
        )


class GridController:
    """
    The greedy controller of a :class:`ValueGrid`, with SB3's ``predict`` signature, for any number of envs.

    :param grid: the values
    :param n_actions: actions tried at each real step
    """

    def __init__(self, grid: ValueGrid, n_actions: int = 161):
        self.grid = grid
        self.actions = np.linspace(-MAX_TORQUE, MAX_TORQUE, n_actions)  # (A,)
        self.t = np.zeros(0, dtype=int)  # steps into each env's episode

    def predict(self, observation: np.ndarray, state=None, episode_start=None, deterministic: bool = True):
        """:return: per env the action maximising the reward plus the next state's value, (n_envs, 1)."""
        n_envs = len(observation)
        if len(self.t) != n_envs:
            self.t = np.zeros(n_envs, dtype=int)
        if episode_start is not None:
            self.t[np.asarray(episode_start, dtype=bool)] = 0
        best = np.empty((n_envs, 1), dtype=np.float32)
        for i, (cos, sin, omega) in enumerate(np.asarray(observation, dtype=np.float64)):
            next_theta, next_omega, reward = step(np.arctan2(sin, cos), omega, self.actions)  # (A,) each
            best[i, 0] = self.actions[np.argmax(reward + self.grid.next_value(self.t[i], next_theta, next_omega))]
        self.t += 1
        return best, None


def evaluation_envs(seed: int, n_envs: int) -> VecEnv:
    """:return: the benchmark's evaluation envs of ``seed``, made as rl-zoo3's ``ExperimentManager.create_envs`` makes them."""
    return make_vec_env(lambda: gym.make("Pendulum-v1"), n_envs=n_envs, seed=seed)


def evaluation_returns(grid: ValueGrid, seed: int, n_evaluations: int, n_episodes: int, n_envs: int) -> np.ndarray:
    """
    :return: the controller's episode returns at each of the first ``n_evaluations`` evaluations of the
        benchmark's evaluation envs of ``seed`` (its episodes, in its order), (n_evaluations, n_episodes)
    """
    env = evaluation_envs(seed, n_envs)
    controller = GridController(grid)
    returns = [
        evaluate_policy(controller, env, n_eval_episodes=n_episodes, deterministic=True, return_episode_rewards=True)[0]
        for _ in range(n_evaluations)  # each call as EvalCallback's
    ]
    return np.array(returns)


def zoo_argument(args_yml: str, name: str) -> int:
    """:return: an int argument of a run's ``args.yml`` (rl-zoo3 writes an OrderedDict's tagged pairs)."""
    match = re.search(rf"- - {name}\n\s*- (-?\d+)", args_yml)
    if match is None:
        raise SystemExit(f"error: no {name} in a run's args.yml")
    return int(match.group(1))


def runs_in(folder: str, n_episodes: int, n_envs: int) -> dict[tuple[str, int], np.ndarray]:
    """
    :param folder: a benchmark folder (``-f``), holding ``<algo>/Pendulum-v1_<n>/``
    :param n_episodes: the evaluations' episodes the runs must have used
    :param n_envs: the evaluation envs the runs must have used
    :return: the episode returns of each run's evaluations by (algo, seed), (n_evaluations, n_episodes)
    """
    runs = {}
    for npz in sorted(Path(folder).glob("*/Pendulum-v1_*/evaluations.npz")):
        args_yml = (npz.parent / "Pendulum-v1" / "args.yml").read_text()
        used = (zoo_argument(args_yml, "eval_episodes"), zoo_argument(args_yml, "n_eval_envs"))
        if used != (n_episodes, n_envs):
            raise SystemExit(
                f"error: {npz.parent} evaluated {used[0]} episodes on {used[1]} envs, not --eval-episodes "
                f"{n_episodes} on --n-eval-envs {n_envs}: its episodes start elsewhere"
            )
        runs[(npz.parent.parent.name, zoo_argument(args_yml, "seed"))] = np.load(npz)["results"]
    if not runs:
        raise SystemExit(f"error: no Pendulum-v1 runs (<algo>/Pendulum-v1_<n>/evaluations.npz) under {folder}")
    return runs


def compare(optimum: np.ndarray, run: np.ndarray, first: int, threshold: float, hard: float) -> dict[str, float]:
    """
    :param optimum: the controller's episode returns, (n_evaluations, n_episodes)
    :param run: a run's, on the same episodes, (n_evaluations, n_episodes)
    :param first: index of the first evaluation counted
    :param threshold: the bar on an evaluation's mean
    :param hard: starts whose best return lies below this are hard (a full swing-up)
    :return: the run's late mean and misses, those the controller avoids, and the regret per episode
        on hard starts and on the others
    """
    n = min(len(optimum), len(run))
    opt, got = optimum[first:n], run[first:n]  # (late evaluations, n_episodes)
    regret, is_hard = opt - got, opt < hard
    below = got.mean(axis=1) < threshold  # (late evaluations,)
    return {
        "late_mean": float(got.mean()),
        "late_below_threshold": int(below.sum()),
        "late_below_threshold_controller_above": int((below & (opt.mean(axis=1) >= threshold)).sum()),
        "late_regret_per_episode": float(regret.mean()),
        "late_regret_hard_starts": float(regret[is_hard].mean()) if is_hard.any() else 0.0,
        "late_regret_other_starts": float(regret[~is_hard].mean()) if (~is_hard).any() else 0.0,
        "late_hard_starts": int(is_hard.sum()),
        "late_evaluations": len(below),
    }


def main() -> None:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--evaluations", type=int, default=20, help="evaluations per run (10,000 steps every 500)")
    parser.add_argument("--eval-episodes", type=int, default=5)
    parser.add_argument("--n-eval-envs", type=int, default=5, help="the benchmark's --n-eval-envs (its default: 5)")
    parser.add_argument("--grids", type=int, nargs="+", default=[201, 401], help="grid points per axis, one run each")
    parser.add_argument("--discounts", type=float, nargs="*", default=[], help="also the discounted problems' policies")
    parser.add_argument("--discount-grid", type=int, default=201, help="grid points per axis for --discounts")
    parser.add_argument("--threshold", type=float, default=-250.0)
    parser.add_argument("--hard", type=float, default=-170.0, help="starts whose best return is below this are hard")
    parser.add_argument("--from-evaluation", type=int, default=5, help="count evaluations from this one on (5: 2,500 steps)")
    parser.add_argument("--runs", nargs="*", default=[], help="benchmark folders (-f) whose Pendulum-v1 runs to compare")
    parser.add_argument("--output", default=None, help="write the results as JSON here")
    args = parser.parse_args()
    if not all(0.0 < gamma < 1.0 for gamma in args.discounts):
        raise SystemExit(f"error: --discounts must lie in (0, 1), got {args.discounts}")
    if not 1 <= args.from_evaluation <= args.evaluations:
        raise SystemExit(f"error: --from-evaluation must lie in 1..{args.evaluations}, got {args.from_evaluation}")
    runs = {  # read first: a bad folder fails before the work
        (folder, *key): value
        for folder in args.runs
        for key, value in runs_in(folder, args.eval_episodes, args.n_eval_envs).items()
    }
    missing = sorted({seed for _, _, seed in runs} - set(args.seeds))
    if missing:
        raise SystemExit(f"error: the runs hold seeds {missing} that --seeds lacks")
    first = args.from_evaluation - 1

    controllers = [(f"grid {size}", size, None) for size in args.grids]
    controllers += [(f"gamma {gamma:g}, grid {args.discount_grid}", args.discount_grid, gamma) for gamma in args.discounts]
    results: dict[str, dict] = {}
    returns_of: dict[str, dict[int, np.ndarray]] = {}
    shape = (args.evaluations, args.eval_episodes, args.n_eval_envs)
    for name, size, gamma in controllers:
        grid = ValueGrid(size, gamma=gamma)
        returns_of[name] = {seed: evaluation_returns(grid, seed, *shape) for seed in args.seeds}
        late = np.array([r[first:].mean(axis=1) for r in returns_of[name].values()])  # (seeds, late evaluations)
        results[name] = {
            "returns": {str(seed): r.tolist() for seed, r in returns_of[name].items()},
            "late_mean": float(late.mean()),
            "late_below_threshold": int((late < args.threshold).sum()),
            "late_evaluations": int(late.size),
            "late_min": float(late.min()),
        }
        print(
            f"{name}: mean from evaluation {args.from_evaluation} on {late.mean():.1f}, "
            f"{(late < args.threshold).sum()} of {late.size} below {args.threshold:g}, lowest {late.min():.1f}"
        )
        for seed, r in returns_of[name].items():
            print(f"  seed {seed}: " + " ".join(f"{x:.0f}" for x in r.mean(axis=1)))
    optimum = returns_of[f"grid {max(args.grids)}"]

    comparisons = {}
    for (folder, algo, seed), returns in runs.items():  # against the finest grid
        row = compare(optimum[seed], returns, first, args.threshold, args.hard)
        comparisons[f"{folder}:{algo}:{seed}"] = row
        print(f"{folder} {algo} seed {seed}: " + ", ".join(f"{k} {v:.1f}" for k, v in row.items()))
    if args.output:
        write_results(args.output, {"args": vars(args), "results": results, "comparisons": comparisons})


if __name__ == "__main__":
    main()
