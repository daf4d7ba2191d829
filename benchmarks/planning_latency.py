"""
Planning cost per env step of ``predict`` on InvertedDoublePendulum-v5, one process, one torch thread.

Times ``model.predict`` of Critic PI2 at its defaults, its actor-only path (``plan_in_predict=False``),
PI2 with horizon 50 (the same K and M, open-loop sequences, Monte Carlo scoring), random-shooting MPC
with horizon 50 and K = 1000, and SB3's DDPG, all on the same observations and interleaved in
rounds of short blocks so machine noise hits each alike; then Critic PI2 with 1, 4 and 16 envs in
one batched call (ms per env step), and with 16 envs again with float32 planning networks
(``bf16_planning=False``; the default rounds the inputs of the hidden GEMMs of batches of 128
samples or more to bfloat16 where the CPU has AMX) and with ``bf16_planning=True`` (the same on any
CPU; without AMX oneDNN may compute them in float32), and the compiled planner (``compile_planner=True``)
with 1, 4, 8 and 16 envs (and 16 in float32), after a first call per batch size that compiles it, and
Critic PI2 with other horizons (``--horizons``). Networks are
untrained. Critic PI2's five trained IDP models of docs/results.md planned within 5 % of them, but
weights that drive SiLU into denormal floats cost more (MPC's trained model: 111-117 ms against
~42). The table also gives each planner's multiply-accumulates per env step (the FLOP floor).

Example::

    python benchmarks/planning_latency.py --steps 300 --output benchmarks/results/planning_latency.json
"""

import argparse
import time

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3 import DDPG
from torch import nn

from sb3_criticpi2 import MPC, PI2, CriticPI2
from sb3_criticpi2.planner import PlannerConfig
from sb3_criticpi2.planning_networks import amx_available, bf16_supported
from sb3_criticpi2.provenance import write_results

PAPER_RATIOS = {"pi2_h50": 78.0, "mpc_h50_k1000": 88.0}  # paper Table 3: PI2 1.09 s, MPC 1.22 s vs 0.0139 s


def observations(env_id: str, n: int, seed: int = 0) -> np.ndarray:
    env = gym.make(env_id)
    obs, _ = env.reset(seed=seed)
    out = []
    for _ in range(n):
        out.append(obs)
        obs, _, term, trunc, _ = env.step(env.action_space.sample())
        if term or trunc:
            obs, _ = env.reset()
    return np.array(out, dtype=np.float32)


def macs(net: nn.Module) -> int:
    """:return: multiply-accumulates of one forward pass of one sample through the linear layers."""
    return sum(m.in_features * m.out_features for m in net.modules() if isinstance(m, nn.Linear))


def planner_macs(model: CriticPI2) -> int:
    """:return: multiply-accumulates of the networks per env step of the planner (outcome functions excluded)."""
    config: PlannerConfig = model.policy.planner_config
    policy = model.policy
    n_planned = config.horizon if config.open_loop else 1
    per_candidate = config.horizon * macs(policy.dynamics.net) + (config.horizon - n_planned) * macs(policy.actor.net)
    if config.use_critic:
        per_candidate += macs(policy.critic.net)
    return sum(config.samples_per_iteration) * per_candidate + macs(policy.actor.net)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="InvertedDoublePendulum-v5")
    parser.add_argument("--steps", type=int, default=300, help="timed steps per variant (about a tenth for PI2 and MPC)")
    parser.add_argument("--warmup", type=int, default=20)
    parser.add_argument("--block", type=int, default=10, help="consecutive calls per variant and round")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument(
        "--horizons", type=int, nargs="*", default=[], help="also time Critic PI2 (one env, eager) with these horizons"
    )
    parser.add_argument("--output", default=None, help="write the table as JSON here")
    args = parser.parse_args()
    th.set_num_threads(args.threads)

    env_id = args.env
    obs = observations(env_id, args.steps + args.warmup + 16)
    models = {
        "criticpi2": CriticPI2("MlpPolicy", env_id, seed=0),
        "pi2_h50": PI2("MlpPolicy", env_id, seed=0),
        "mpc_h50_k1000": MPC("MlpPolicy", env_id, seed=0),
        "criticpi2_actor_only": CriticPI2("MlpPolicy", env_id, seed=0, policy_kwargs=dict(plan_in_predict=False)),
        "ddpg": DDPG("MlpPolicy", env_id, seed=0),
    }
    models.update({f"criticpi2_h{h}": CriticPI2("MlpPolicy", env_id, seed=0, horizon=h) for h in args.horizons})
    fp32 = CriticPI2("MlpPolicy", env_id, seed=0, policy_kwargs=dict(bf16_planning=False))
    # bf16_planning=True on any CPU (the default turns it on with AMX only), where torch has the flag.
    bf16_on = CriticPI2("MlpPolicy", env_id, seed=0, policy_kwargs=dict(bf16_planning=True)) if bf16_supported() else None
    # compile_planner=True with the same weights: as a user gets it (wide bfloat16 batches stay eager), and in float32.
    compiled = CriticPI2("MlpPolicy", env_id, seed=0, policy_kwargs=dict(compile_planner=True))
    compiled_fp32 = CriticPI2("MlpPolicy", env_id, seed=0, policy_kwargs=dict(compile_planner=True, bf16_planning=False))
    first_call_s = {}
    for model, sizes in ((compiled, (1, 4, 8)), (compiled_fp32, (16,))):
        model.policy.load_state_dict(models["criticpi2"].policy.state_dict())
        for n in sizes:  # compile each batch size before timing; its first call is the compilation
            start = time.perf_counter()
            model.predict(obs[:n], deterministic=False)
            first_call_s[n] = time.perf_counter() - start
        if model.policy._compiled_planner.failure is not None:
            raise SystemExit(f"compile_planner failed here: {model.policy._compiled_planner.failure}")
    models["criticpi2_compiled"] = compiled
    slow = {"pi2_h50", "mpc_h50_k1000"}
    times: dict[str, list[float]] = {name: [] for name in models}
    batched = {f"criticpi2_{n}envs_per_env": (models["criticpi2"], n) for n in (1, 4, 8, 16)}
    batched["criticpi2_16envs_fp32_per_env"] = (fp32, 16)
    if bf16_on is not None:
        batched["criticpi2_16envs_bf16_per_env"] = (bf16_on, 16)
    batched.update({f"criticpi2_compiled_{n}envs_per_env": (compiled, n) for n in (4, 8, 16)})
    batched["criticpi2_compiled_16envs_fp32_per_env"] = (compiled_fp32, 16)
    times.update({name: [] for name in batched})
    # Rounds of blocks: each variant runs ``--block`` consecutive calls per round (the first one
    # untimed, it pays for the caches the other variants evicted); PI2 and MPC every tenth round.
    block = args.block
    for r in range(-(args.warmup // block), args.steps // (block - 1) + 1):
        for name, model in models.items():
            if name in slow and r % 10 != 0:
                continue
            start_row = (max(r, 0) * block) % (len(obs) - block)
            for j in range(block):
                x = obs[start_row + j : start_row + j + 1]
                start = time.perf_counter()
                model.predict(x, deterministic=False)
                if r >= 0 and j > 0:
                    times[name].append(1000.0 * (time.perf_counter() - start))
        for name, (model, n) in batched.items():
            for j in range(block):
                x = obs[(max(r, 0) * block + j) % (len(obs) - n) :][:n]
                start = time.perf_counter()
                model.predict(x, deterministic=False)
                if r >= 0 and j > 0:
                    times[name].append(1000.0 * (time.perf_counter() - start) / n)
    rows = {}
    for name, t in times.items():
        t = np.array(t)
        rows[name] = dict(median_ms=float(np.median(t)), p90_ms=float(np.percentile(t, 90)), mean_ms=float(t.mean()), n=len(t))
    for name in ("criticpi2", "pi2_h50", "mpc_h50_k1000", *(f"criticpi2_h{h}" for h in args.horizons)):
        rows[name]["macs_per_step"] = planner_macs(models[name])

    cfg = {k: v for k, v in vars(models["criticpi2"].policy.planner_config).items()}
    bf16 = models["criticpi2"].policy.planning_networks().bf16
    print(f"{env_id}, torch threads {args.threads}, Critic PI2 planner {cfg}, net_arch {models['criticpi2'].policy.net_arch}")
    print(f"AMX: {amx_available()}, bfloat16 hidden GEMMs (batches >= 128 samples) in the default: {bf16}")
    print("| variant | median ms/step | p90 ms/step | mean ms/step | steps timed | MACs/step |\n|---|---|---|---|---|---|")
    for name, r in rows.items():
        mac = f"{r['macs_per_step'] / 1e6:.1f}M" if "macs_per_step" in r else ""
        print(f"| {name} | {r['median_ms']:.3f} | {r['p90_ms']:.3f} | {r['mean_ms']:.3f} | {r['n']} | {mac} |")
    ref = rows["criticpi2"]["median_ms"]
    for name, paper in PAPER_RATIOS.items():
        print(f"ratio {name} / Critic PI2: {rows[name]['median_ms'] / ref:.1f}x (paper {paper:.0f}x)")
    for name in ("criticpi2", "criticpi2_compiled"):
        print(f"ratio {name} / DDPG predict: {rows[name]['median_ms'] / rows['ddpg']['median_ms']:.1f}x")
    print(
        "compile_planner first call (compilation) per batch size, s: "
        + ", ".join(f"{n}: {t:.1f}" for n, t in first_call_s.items())
    )
    if args.output:
        write_results(
            args.output,
            {
                "env": env_id,
                "threads": args.threads,
                "planner": cfg,
                "bf16": bf16,
                "rows": rows,
                "compile_first_call_s": first_call_s,
            },
        )


if __name__ == "__main__":
    main()
