"""
Figures and tables from a benchmark's zoo logs (the paper's Fig. 3, Fig. 4 and Table 3).

Reads every finished run under ``-f`` (see :mod:`sb3_criticpi2.benchmark`) and writes to ``-o``:

- ``learning_curves_<env>.png``: evaluation return against env steps, the mean over seeds with a
  min-max band, one line per algorithm ending in a cross at its budget, a dashed line at Critic
  PI2's mean at the end of its budget (Fig. 3);
- ``ablations_<env>.png``: Critic PI2 against its ablations (Fig. 4);
- ``steps_to_threshold.md``: first evaluation at or above the env's threshold (1000 on
  InvertedPendulum, 9,300 on InvertedDoublePendulum), median and range over seeds;
- ``planning_cost.md``: mean and median ms per env step of ``predict`` for each algorithm's saved
  model, timed in this process on one torch thread on the same observations (Table 3);
- ``suite.md``: on every env of :mod:`sb3_criticpi2.suite` where Critic PI2 and SAC ran, their mean
  returns at 10, 25, 50 and 100 % of the budget, the step at which Critic PI2's mean first reaches
  SAC's final mean, the evaluations where it is below SAC's, and its planning ms per step;
- ``summary.json``: all of the above as numbers.

Example::

    python -m sb3_criticpi2.report -f logs -o docs/results
"""

import argparse
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

from sb3_criticpi2.benchmark import Run, RunRecord, finished_runs
from sb3_criticpi2.provenance import write_results
from sb3_criticpi2.suite import BUDGET_FRACTIONS, SUITE

THRESHOLDS = {
    "InvertedPendulum-v4": 1000.0,
    "InvertedPendulum-v5": 1000.0,
    "InvertedDoublePendulum-v4": 9300.0,
    "InvertedDoublePendulum-v5": 9300.0,
}
BASELINES = ("criticpi2", "pi2", "mpc", "ddpg", "sac")
ABLATIONS = ("criticpi2", "criticpi2_nocritic", "criticpi2_greedy", "criticpi2_noactor")
LABELS = {
    "criticpi2": "Critic PI2",
    "pi2": "PI2 (H=50)",
    "mpc": "MPC (H=50, K=1000)",
    "ddpg": "DDPG",
    "sac": "SAC",
    "criticpi2_nocritic": "no critic",
    "criticpi2_greedy": "greedy keep-best (the paper's)",
    "criticpi2_noactor": "no actor training",
}
# Paper Table 3, mean seconds per step (GTX1660Ti + i7-9750H).
PAPER_COST_S = {"criticpi2": 0.0139, "pi2": 1.09, "mpc": 1.22, "ddpg": 0.001}


def load_curve(record: RunRecord) -> tuple[np.ndarray, np.ndarray]:
    """
    :param record: a finished run
    :return: evaluation env steps (E,) and mean evaluation return at each (E,)
    """
    with np.load(record.path / "evaluations.npz") as data:
        return np.asarray(data["timesteps"]), np.asarray(data["results"]).mean(axis=1)


def collect(runs: dict[Run, RunRecord]) -> dict[str, dict[str, dict[int, tuple[np.ndarray, np.ndarray]]]]:
    """
    :param runs: the finished runs of a log folder (see :func:`~sb3_criticpi2.benchmark.finished_runs`)
    :return: env -> algo -> seed -> (steps, returns) of every finished run with evaluations
    """
    curves: dict[str, dict[str, dict[int, tuple[np.ndarray, np.ndarray]]]] = defaultdict(lambda: defaultdict(dict))
    for run, record in sorted(runs.items(), key=lambda kv: str(kv[1].path)):
        if (record.path / "evaluations.npz").is_file():
            curves[run.env][run.algo][run.seed] = load_curve(record)
    return curves


def seed_table(per_seed: dict[int, tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    """
    :param per_seed: seed -> (steps, returns)
    :return: the evaluation steps all seeds share (E,) and the returns there (seeds, E)
    """
    common = sorted(set.intersection(*(set(steps.tolist()) for steps, _ in per_seed.values())))
    table = np.array([[dict(zip(s.tolist(), r, strict=True))[t] for t in common] for s, r in per_seed.values()])  # (seeds, E)
    return np.array(common), table


def mean_std(per_seed: dict[int, tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    Mean and std over seeds at the evaluation steps all seeds share.

    :param per_seed: seed -> (steps, returns)
    :return: steps, mean, std
    """
    steps, table = seed_table(per_seed)
    return steps, table.mean(axis=0), table.std(axis=0)


def steps_to_threshold(steps: np.ndarray, returns: np.ndarray, threshold: float) -> int | None:
    """:return: the first evaluation step whose mean return reaches ``threshold``, or None."""
    hit = np.nonzero(returns >= threshold)[0]
    return int(steps[hit[0]]) if len(hit) else None


def plot_curves(curves: dict, algos: tuple[str, ...], env_id: str, path: Path, title: str) -> bool:
    """
    One figure: the mean over seeds per algorithm with its min-max band over seeds (never beyond the
    returns the seeds reached), a cross at the end of each curve's budget, and a dashed line at
    Critic PI2's mean at the end of its budget.

    :return: whether anything was drawn
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    present = [a for a in algos if a in curves.get(env_id, {})]
    if not present:
        return False
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    spans = []
    for algo in present:
        steps, table = seed_table(curves[env_id][algo])
        mean = table.mean(axis=0)
        n = len(curves[env_id][algo])
        label = f"{LABELS.get(algo, algo)} ({n} seed{'s' if n > 1 else ''}, {steps[-1]:,} steps)"
        (line,) = ax.plot(steps, mean, marker="o", markersize=3, label=label)
        ax.fill_between(steps, table.min(axis=0), table.max(axis=0), color=line.get_color(), alpha=0.15)
        ax.plot(steps[-1], mean[-1], marker="x", markersize=9, color=line.get_color())  # the end of its budget
        spans.append(steps)
        if algo == "criticpi2":
            final = f"Critic PI2 at {steps[-1]:,} steps: {mean[-1]:,.0f}"
            ax.axhline(mean[-1], color=line.get_color(), linestyle="--", linewidth=1, label=final)
    all_steps = np.concatenate(spans)
    if all_steps.max() > 20 * all_steps.min():
        ax.set_xscale("log")  # budgets differ by more than an order of magnitude
    ax.set_xlabel("env steps")
    ax.set_ylabel("evaluation return (mean over episodes)")
    ax.set_title(f"{title}\nline: mean over seeds; band: min-max over seeds; x: end of the budget", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return True


def threshold_table(curves: dict) -> tuple[str, dict]:
    """:return: the steps-to-threshold markdown table and its numbers."""
    lines = [
        "| env (threshold) | algorithm | seeds reaching | median steps, seeds reaching | range | per seed |",
        "|---|---|---|---|---|---|",
    ]
    numbers: dict = {}
    for env_id in sorted(curves):
        threshold = THRESHOLDS.get(env_id)
        if threshold is None:
            continue
        order = BASELINES + ABLATIONS
        for algo in sorted(curves[env_id], key=lambda a: order.index(a) if a in order else len(order)):
            per_seed = curves[env_id][algo]
            hits = {seed: steps_to_threshold(s, r, threshold) for seed, (s, r) in sorted(per_seed.items())}
            budget = {seed: int(s[-1]) for seed, (s, _) in per_seed.items()}
            reached = [v for v in hits.values() if v is not None]
            median = f"{np.median(reached):.0f}" if reached else "not reached"
            span = f"{min(reached)}-{max(reached)}" if reached else "-"
            each = ", ".join(f"{seed}: {v if v is not None else f'not in {budget[seed]}'}" for seed, v in hits.items())
            lines.append(f"| {env_id} ({threshold:g}) | {algo} | {len(reached)}/{len(hits)} | {median} | {span} | {each} |")
            numbers.setdefault(env_id, {})[algo] = {"threshold": threshold, "per_seed": hits, "budget": budget}
    return "\n".join(lines) + "\n", numbers


def time_predict(records: dict[str, RunRecord], env_id: str, n_steps: int, seed: int = 0) -> dict[str, dict]:
    """
    Time ``predict`` of each algorithm's saved model on the same observations, one torch thread.

    :param records: algo -> a finished run on ``env_id``
    :param env_id: the env
    :param n_steps: timed steps per algorithm (a tenth, at least 20, for the horizon-50 planners)
    :param seed: seed of the env producing the observations
    :return: algo -> mean/median ms per step
    """
    import gymnasium as gym
    import torch as th
    from rl_zoo3.utils import ALGOS

    from sb3_criticpi2.zoo import register

    register()
    th.set_num_threads(1)
    env = gym.make(env_id)
    obs, _ = env.reset(seed=seed)
    observations = []
    for _ in range(n_steps + 10):
        observations.append(obs)
        obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            obs, _ = env.reset()
    rows = {}
    for algo, record in records.items():
        model = ALGOS[algo].load(record.path / f"{env_id}.zip", device="cpu", buffer_size=1)
        n = n_steps if algo not in ("pi2", "mpc") else max(20, n_steps // 10)
        for x in observations[:10]:
            model.predict(x, deterministic=True)
        times = []
        for x in observations[10 : 10 + n]:
            start = time.perf_counter()
            model.predict(x, deterministic=True)
            times.append(1000.0 * (time.perf_counter() - start))
        rows[algo] = {"mean_ms": float(np.mean(times)), "median_ms": float(np.median(times)), "n": n}
        config = getattr(model.policy, "planner_config", None)
        if config is not None:
            rows[algo]["K"] = list(config.samples_per_iteration)
            rows[algo]["M"] = config.n_iterations
            rows[algo]["H"] = config.horizon
    return rows


def cost_table(rows: dict[str, dict], env_id: str) -> str:
    """:return: the planning-cost markdown table (Table 3)."""
    ref = rows.get("criticpi2", {}).get("median_ms")
    lines = [
        f"Planning cost of `predict` per env step on {env_id}, one process, one torch thread.\n",
        "| algorithm | K per iteration | M | H | mean ms/step | median ms/step | median / Critic PI2 | paper mean (GPU) "
        "| paper ratio |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for algo, row in rows.items():
        ratio = f"{row['median_ms'] / ref:.3g}x" if ref else "-"
        paper = PAPER_COST_S.get(algo)
        paper_ratio = f"{paper / PAPER_COST_S['criticpi2']:.3g}x" if paper is not None else "-"
        paper_ms = f"{1000 * paper:.1f} ms" if paper is not None else "-"
        name = LABELS.get(algo, algo)
        k = ", ".join(map(str, row["K"])) if "K" in row else "-"
        planner = f"{k} | {row.get('M', '-')} | {row.get('H', '-')}"
        lines.append(
            f"| {name} | {planner} | {row['mean_ms']:.3f} | {row['median_ms']:.3f} | {ratio} | {paper_ms} | {paper_ratio} |"
        )
    return "\n".join(lines) + "\n"


def return_at(steps: np.ndarray, mean: np.ndarray, step: float) -> float | None:
    """:return: the mean return of the last evaluation at or before ``step``, or None if there is none."""
    before = np.nonzero(steps <= step)[0]
    return float(mean[before[-1]]) if len(before) else None


def suite_table(curves: dict, planning_ms: dict[str, float]) -> tuple[str, dict]:
    """
    The suite section: Critic PI2 against SAC on every suite env where both ran.

    :param curves: see :func:`collect`
    :param planning_ms: env -> median ms per step of Critic PI2's ``predict`` (may lack envs)
    :return: the markdown and its numbers
    """
    returns = [
        "| env | budget | algorithm | seeds | " + " | ".join(f"{f:.0%} of budget" for f in BUDGET_FRACTIONS) + " |",
        "|---|---|---|---|" + "---|" * len(BUDGET_FRACTIONS),
    ]
    against = [
        "| env | SAC's final mean | Critic PI2 first reaches it at | within 1/3 of the budget | "
        "evaluations where Critic PI2's mean < SAC's | Critic PI2 planning ms/step |",
        "|---|---|---|---|---|---|",
    ]
    numbers: dict = {}
    for env_id, spec in SUITE.items():
        runs = curves.get(env_id, {})
        if "criticpi2" not in runs or "sac" not in runs:
            continue
        means = {}
        for algo in ("criticpi2", "sac"):
            steps, mean, _ = mean_std(runs[algo])
            means[algo] = (steps, mean)
            at = [return_at(steps, mean, f * spec.budget) for f in BUDGET_FRACTIONS]
            cells = " | ".join("-" if v is None else f"{v:,.1f}" for v in at)
            returns.append(f"| {env_id} | {spec.budget:,} | {LABELS[algo]} | {len(runs[algo])} | {cells} |")
            numbers.setdefault(env_id, {})[algo] = {"at_fractions": dict(zip(BUDGET_FRACTIONS, at, strict=True))}
        sac_final = float(means["sac"][1][-1])
        steps, mean = means["criticpi2"]
        reach = steps_to_threshold(steps, mean, sac_final)
        shared = sorted(set(steps.tolist()) & set(means["sac"][0].tolist()))
        ours = dict(zip(steps.tolist(), mean, strict=True))
        theirs = dict(zip(means["sac"][0].tolist(), means["sac"][1], strict=True))
        below = [t for t in shared if ours[t] < theirs[t]]
        within = "yes" if reach is not None and reach <= spec.budget / 3 else "no"
        ms = planning_ms.get(env_id)
        against.append(
            f"| {env_id} | {sac_final:,.1f} | {'not reached' if reach is None else f'{reach:,}'} | {within} | "
            f"{len(below)} of {len(shared)} | {'-' if ms is None else f'{ms:.2f}'} |"
        )
        numbers[env_id].update(
            sac_final=sac_final, criticpi2_reaches_sac_final=reach, below_sac=below, planning_ms=ms, budget=spec.budget
        )
    if len(returns) == 2:
        return "", numbers
    text = (
        "Mean evaluation return over seeds (5 deterministic episodes each) at the last evaluation within each share "
        "of the budget.\n\n" + "\n".join(returns) + "\n\n" + "\n".join(against) + "\n"
    )
    return text, numbers


def main(argv: list[str] | None = None) -> None:
    """
    Command-line entry point.

    :param argv: command-line arguments (default: ``sys.argv[1:]``)
    """
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("-f", "--log-folder", default="logs")
    parser.add_argument("-o", "--output", default="docs/results")
    parser.add_argument("--timing-env", default="InvertedDoublePendulum-v5", help="env of the planning-cost table")
    parser.add_argument("--timing-steps", type=int, default=200, help="timed predict calls per algorithm (0: no table)")
    parser.add_argument("--ablation-env", default="InvertedDoublePendulum-v5")
    args = parser.parse_args(argv)

    runs = finished_runs(args.log_folder)
    curves = collect(runs)
    if not curves:
        raise SystemExit(f"error: no finished runs with evaluations.npz under {args.log_folder!r}")
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for env_id in sorted(curves):
        path = out / f"learning_curves_{env_id}.png"
        if plot_curves(curves, BASELINES, env_id, path, f"{env_id}: Critic PI2 and baselines"):
            written.append(path)
    if args.ablation_env in curves and any(a in curves[args.ablation_env] for a in ABLATIONS[1:]):
        path = out / f"ablations_{args.ablation_env}.png"
        plot_curves(curves, ABLATIONS, args.ablation_env, path, f"{args.ablation_env}: ablations of Critic PI2")
        written.append(path)

    table, thresholds = threshold_table(curves)
    (out / "steps_to_threshold.md").write_text(table)
    written.append(out / "steps_to_threshold.md")
    summary: dict = {"steps_to_threshold": thresholds, "curves": {}}
    for env_id, per_algo in curves.items():
        for algo, per_seed in per_algo.items():
            steps, mean, std = mean_std(per_seed)
            summary["curves"].setdefault(env_id, {})[algo] = {
                "steps": steps.tolist(),
                "mean": mean.tolist(),
                "std": std.tolist(),
                "seeds": sorted(per_seed),
            }

    if args.timing_steps > 0:
        records = {}
        for run, record in sorted(runs.items(), key=lambda kv: kv[0].seed):
            if run.env == args.timing_env and run.algo in BASELINES:
                records.setdefault(run.algo, record)
        records = {a: records[a] for a in BASELINES if a in records}
        if records:
            rows = time_predict(records, args.timing_env, args.timing_steps)
            (out / "planning_cost.md").write_text(cost_table(rows, args.timing_env))
            written.append(out / "planning_cost.md")
            summary["planning_cost"] = {"env": args.timing_env, "rows": rows}
    planning: dict[str, float] = {}
    if args.timing_steps > 0:
        for env_id in SUITE:
            seed0 = sorted((r for r in runs if r.env == env_id and r.algo == "criticpi2"), key=lambda r: r.seed)
            if seed0 and env_id in curves and "sac" in curves[env_id]:
                rows = time_predict({"criticpi2": runs[seed0[0]]}, env_id, args.timing_steps)
                planning[env_id] = rows["criticpi2"]["median_ms"]
    suite_text, suite_numbers = suite_table(curves, planning)
    if suite_text:
        (out / "suite.md").write_text(suite_text)
        written.append(out / "suite.md")
        summary["suite"] = suite_numbers
    write_results(out / "summary.json", summary)
    written.append(out / "summary.json")
    for path in written:
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
