"""
Does ``torch.compile`` speed up a training update? Milliseconds per update of Critic PI2's losses
(dynamics, learned reward and termination, actor imitation, critic on n-step targets), their
backward pass and the Adam step, eager against the losses compiled with inductor, in one process
with ``torch.set_num_threads(1)``.

A model with the class defaults (the actor's value gradient off, whose ``requires_grad`` switching
does not trace) collects ``--fill`` env steps and samples one batch; then eager and compiled take
turns running ``--updates`` updates on it, ``--repeats`` times, beside ``train`` itself (fresh
batches, Polyak averaging and logging included); it prints medians and the seconds the first
compiled call took.

Example::

    python benchmarks/compiled_update.py --env HalfCheetah-v5 --output benchmarks/results/compiled_update.json
"""

import argparse
import time

import gymnasium as gym
import numpy as np
import torch as th
import torch.nn.functional as F

from sb3_criticpi2 import CriticPI2
from sb3_criticpi2.provenance import write_results
from sb3_criticpi2.vtrace import bootstrap_observations, nstep_targets


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="HalfCheetah-v5")
    parser.add_argument("--fill", type=int, default=800, help="env steps collected before timing")
    parser.add_argument("--updates", type=int, default=40, help="updates per turn")
    parser.add_argument("--repeats", type=int, default=8, help="turns per variant")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--output", default=None, help="write the table as JSON here")
    args = parser.parse_args()
    th.set_num_threads(1)
    model = CriticPI2("MlpPolicy", gym.make(args.env), seed=args.seed, actor_value_gradient=0.0)
    model.learn(args.fill)
    policy = model.policy
    seq = model.replay_buffer.sample_sequences(model.batch_size, model.vtrace_steps)
    obs0, act0, next0 = seq.observations[:, 0].float(), seq.actions[:, 0], seq.next_observations[:, 0].float()
    bootstrap_obs = bootstrap_observations(seq.next_observations.float(), seq.mask)  # (B, obs_dim)

    def losses() -> th.Tensor:
        """The sum of the update's losses, as in ``CriticPI2.train``."""
        loss = policy.dynamics.loss(obs0, act0, next0)
        if policy.reward_model is not None:
            reward_loss, termination_loss = policy.reward_model.loss(
                obs0, act0, next0, seq.rewards[:, 0], seq.terminations[:, 0]
            )
            loss = loss + reward_loss + (0.0 if termination_loss is None else termination_loss)
        loss = loss + F.mse_loss(policy.actor(obs0), seq.expert_actions[:, 0])
        with th.no_grad():
            targets = nstep_targets(
                policy.critic_target.bounded(bootstrap_obs), seq.rewards, seq.terminations, seq.mask, model.gamma
            )
        return loss + F.mse_loss(policy.critic(obs0), targets)

    compiled = th.compile(losses)
    start = time.perf_counter()
    compiled().backward()
    compile_s = time.perf_counter() - start
    policy.optimizer.zero_grad()

    times: dict[str, list[float]] = {"train": [], "eager": [], "compiled": []}
    for _ in range(args.repeats):
        start = time.perf_counter()
        model.train(args.updates, model.batch_size)  # the whole update: sampling, Polyak, logging too
        times["train"].append(1000.0 * (time.perf_counter() - start) / args.updates)
        for name, fn in (("eager", losses), ("compiled", compiled)):
            start = time.perf_counter()
            for _ in range(args.updates):
                policy.optimizer.zero_grad()
                fn().backward()
                policy.optimizer.step()
            times[name].append(1000.0 * (time.perf_counter() - start) / args.updates)
    medians = {name: float(np.median(values)) for name, values in times.items()}
    print(f"{args.env}, batch {model.batch_size}, medians of {args.repeats} turns of {args.updates} updates")
    print(
        f"train() {medians['train']:.2f} ms; its losses, backward and Adam step on one batch: eager "
        f"{medians['eager']:.2f} ms, compiled {medians['compiled']:.2f} ms "
        f"({medians['compiled'] / medians['eager']:.2f}x), first compiled call {compile_s:.1f} s"
    )
    if args.output:
        write_results(args.output, dict(env=args.env, ms=medians, compile_s=compile_s, turns_ms=times))


if __name__ == "__main__":
    main()
