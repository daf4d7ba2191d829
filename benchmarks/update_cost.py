"""
Cost of one training update: milliseconds per ``train`` update step of Critic PI2 with imitation only
and with the actor's value gradient on all rows, on a sub-batch or on every d-th update
(``value_gradient_delay``), with the model trained on every d-th update (``model_delay``), with
critic targets from k imagined steps (``value_expansion``), and each of those with the update's
products through oneDNN (``bf16_training``, ``--bf16-training``), in one process with
``torch.set_num_threads(1)``.

A model with the class defaults collects ``--fill`` env steps; then the settings take turns running
``--updates`` updates on the same replay data, ``--repeats`` times, and the table gives the median of
each (the networks keep learning across turns, so every setting sees the same mix of weights).

Example::

    python benchmarks/update_cost.py --env HalfCheetah-v5 --output benchmarks/results/update_cost.json
    python benchmarks/update_cost.py --env Hopper-v5 --sub-batches all --delays --model-delays 2
    python benchmarks/update_cost.py --env HalfCheetah-v5 --sub-batches all --delays --value-expansions 3 5
    python benchmarks/update_cost.py --env InvertedDoublePendulum-v5 --sub-batches all --delays --bf16-training
"""

import argparse
import time

import gymnasium as gym
import numpy as np
import torch as th

from sb3_criticpi2 import CriticPI2
from sb3_criticpi2.provenance import write_results
from sb3_criticpi2.value_gradient import VALUE_GRADIENT_WEIGHT


def parse_batch_size(text: str) -> int | None:
    """:return: a value-gradient sub-batch size, ``all`` as None (every row)."""
    return None if text == "all" else int(text)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="HalfCheetah-v5")
    parser.add_argument("--fill", type=int, default=800, help="env steps collected before timing")
    parser.add_argument("--updates", type=int, default=40, help="updates per turn")
    parser.add_argument("--repeats", type=int, default=8, help="turns per setting")
    parser.add_argument(
        "--sub-batches",
        nargs="*",
        type=parse_batch_size,
        default=[None, 64, 32],
        help="value_gradient_batch_size values (all: every row)",
    )
    parser.add_argument("--delays", nargs="*", type=int, default=[2], help="value_gradient_delay values (on every row)")
    parser.add_argument(
        "--model-delays", nargs="*", type=int, default=[], help="model_delay values (the value gradient on every row)"
    )
    parser.add_argument(
        "--value-expansions",
        nargs="*",
        type=int,
        default=[],
        help="value_expansion values (the value gradient on every row, the model on every update)",
    )
    parser.add_argument(
        "--bf16-training", action="store_true", help="also every setting with bf16_training=True (torch >= 2.9)"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--output", default=None, help="write the table as JSON here")
    args = parser.parse_args()
    th.set_num_threads(1)
    model = CriticPI2("MlpPolicy", gym.make(args.env), seed=args.seed)
    model.learn(args.fill)
    # (alpha, value_gradient_batch_size, value_gradient_delay, model_delay, value_expansion, bf16_training):
    # imitation only first, then the value gradient per sub-batch, per delay, per model delay and per
    # expansion; with --bf16-training each of them again through oneDNN
    vg = VALUE_GRADIENT_WEIGHT
    settings = [(0.0, None, 1, 1, 0, False)] + [(vg, size, 1, 1, 0, False) for size in args.sub_batches]
    settings += [(vg, None, delay, 1, 0, False) for delay in args.delays]
    settings += [(vg, None, 1, delay, 0, False) for delay in args.model_delays]
    settings += [(vg, None, 1, 1, steps, False) for steps in args.value_expansions]
    if args.bf16_training:
        settings += [(*setting[:-1], True) for setting in settings]
    times: dict[tuple[float, int | None, int, int, int, bool], list[float]] = {s: [] for s in settings}
    for _ in range(args.repeats):
        for setting in settings:
            alpha, size, delay, model_delay, steps, bf16 = setting
            model.actor_value_gradient, model.value_gradient_batch_size = alpha, size
            model.value_gradient_delay, model.model_delay, model.value_expansion = delay, model_delay, steps
            model.bf16_training_active = bf16  # "auto" resolves per machine; each setting here says which
            start = time.perf_counter()
            model.train(args.updates, model.batch_size)
            times[setting].append(1000.0 * (time.perf_counter() - start) / args.updates)
    base = float(np.median(times[settings[0]]))
    rows = {}
    print(f"{args.env}, batch {model.batch_size}, medians of {args.repeats} turns of {args.updates} updates")
    print(
        "| actor_value_gradient | value_gradient_batch_size | value_gradient_delay | model_delay | value_expansion "
        "| bf16_training | ms per update | against imitation only |\n|---|---|---|---|---|---|---|---|"
    )
    for (alpha, size, delay, model_delay, steps, bf16), values in times.items():
        median, size_text = float(np.median(values)), "all" if size is None else str(size)
        name = "imitation only" if alpha == 0 else f"{alpha:g}, {size_text} rows"
        name += f", every {delay} updates" if delay > 1 else ""
        name += f", the model every {model_delay} updates" if model_delay > 1 else ""
        name += f", targets from {steps} imagined steps" if steps > 0 else ""
        name += ", bf16_training" if bf16 else ""
        rows[name] = dict(ms_per_update=median, ratio=median / base, turns_ms=values)
        print(
            f"| {alpha:g} | {size_text} | {delay} | {model_delay} | {steps} | {bf16} | {median:.2f} | {median / base:.2f}x |"
        )
    if args.output:
        write_results(args.output, dict(env=args.env, batch_size=model.batch_size, rows=rows))


if __name__ == "__main__":
    main()
