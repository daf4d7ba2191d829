"""Small settings shared by the tests: each trains in seconds; the planner and every network still run."""

FAST = dict(
    n_samples=16,
    n_iterations=2,
    horizon=2,
    train_freq=50,
    learning_starts=50,
    gradient_steps=5,
    batch_size=32,
    vtrace_steps=3,
    policy_kwargs=dict(net_arch=[32, 32]),
)
