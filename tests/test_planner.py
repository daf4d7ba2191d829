import pytest
import torch as th

from sb3_criticpi2.planner import PlannerConfig, _mean_columns, imagine_returns, pi2_weights, plan

TARGET = 0.6


def toy_problem():
    """1-D point: s' = s + 0.5 a, reward -(s' - 0.6)^2, no termination, V = 0. From s, a* = 2 (0.6 - s)."""

    def actor(s):
        return th.zeros(s.shape[0], 1)

    def dynamics(s, a):
        return s + 0.5 * a

    def reward(s, a, s2):
        return -((s2[:, 0] - TARGET) ** 2)

    def value(s):
        return th.zeros(s.shape[0])

    return actor, dynamics, reward, value


def never_ends(reward):
    """Outcome function of a reward with no termination."""
    return lambda s, a, s2: (reward(s, a, s2), th.zeros(s2.shape[0], dtype=th.bool))


def recording(reward):
    """:return: the reward function, recording every call's actions and rewards, and those two lists."""
    seen_actions, seen_rewards = [], []

    def recording_reward(s, a, s2):
        r = reward(s, a, s2)
        seen_actions.append(a.clone())
        seen_rewards.append(r.clone())
        return r

    return recording_reward, seen_actions, seen_rewards


@pytest.mark.parametrize("greedy", [True, False])
def test_planned_action_beats_actor_and_approaches_optimum(greedy):
    actor, dynamics, reward, value = toy_problem()
    obs = th.tensor([[0.0], [0.2], [0.5]])
    optimum = (2 * (TARGET - obs)).clamp(-1, 1)  # (3, 1); for s = 0 the bound binds
    config = PlannerConfig(n_samples=256, n_iterations=4, horizon=1, greedy=greedy)
    result = plan(obs, actor, dynamics, never_ends(reward), value, config, 0.99, th.Generator().manual_seed(0))

    def score(a):
        return reward(obs, a, dynamics(obs, a))

    assert (score(result.action) > score(actor(obs))).all()
    assert th.allclose(result.action, optimum, atol=0.05)


def test_equal_costs_give_uniform_finite_weights():
    weights = pi2_weights(th.full((2, 7), 3.0), temperature=0.1)
    assert th.isfinite(weights).all()
    assert th.allclose(weights, th.full((2, 7), 1 / 7))
    # And the planner still returns finite actions when every candidate scores the same.
    actor, dynamics, _, value = toy_problem()
    config = PlannerConfig(n_samples=16, n_iterations=3, horizon=2, greedy=False)
    flat = never_ends(lambda s, a, s2: th.ones(s.shape[0]))
    result = plan(th.zeros(4, 1), actor, dynamics, flat, value, config, 0.99, th.Generator().manual_seed(1))
    assert th.isfinite(result.action).all()


def test_weights_follow_eq_9():
    costs = th.tensor([[0.0, 1.0, 2.0, 4.0]])
    expected = th.softmax(-(costs - 0.0) / 4.0 / 0.5, dim=-1)
    assert th.allclose(pi2_weights(costs, 0.5), expected)


def test_greedy_returns_best_candidate_seen():
    actor, dynamics, reward, value = toy_problem()
    recording_reward, seen_actions, seen_rewards = recording(reward)

    obs = th.tensor([[0.1]])
    config = PlannerConfig(n_samples=32, n_iterations=3, horizon=1, greedy=True, temperature=1.0)
    outcome = never_ends(recording_reward)
    result = plan(obs, actor, dynamics, outcome, value, config, 0.99, th.Generator().manual_seed(3))
    actions, rewards = th.cat(seen_actions), th.cat(seen_rewards)
    best = rewards.argmax()
    assert th.allclose(result.action[0], actions[best])
    assert result.score.item() == pytest.approx(rewards[best].item())


def test_batch_of_envs_equals_each_env_alone():
    th.manual_seed(0)
    nets = [th.nn.Linear(3, 1), th.nn.Linear(4, 3), th.nn.Linear(3, 1)]
    actor = lambda s: th.tanh(nets[0](s))  # noqa: E731
    dynamics = lambda s, a: s + 0.1 * th.tanh(nets[1](th.cat([s, a], dim=1)))  # noqa: E731
    outcome = lambda s, a, s2: (-(s2**2).sum(dim=1), s2[:, 0].abs() > 2.0)  # noqa: E731
    value = lambda s: nets[2](s).squeeze(-1)  # noqa: E731
    config = PlannerConfig(n_samples=64, n_iterations=3, horizon=3)
    obs = th.randn(5, 3)
    noise = th.randn(3, 5, 64, 1, 1, generator=th.Generator().manual_seed(7))
    with th.no_grad():
        batched = plan(obs, actor, dynamics, outcome, value, config, 0.99, th.Generator(), noise=noise)
        for b in range(5):
            alone = plan(
                obs[b : b + 1],
                actor,
                dynamics,
                outcome,
                value,
                config,
                0.99,
                th.Generator(),
                noise=noise[:, b : b + 1],
            )
            assert th.allclose(alone.action, batched.action[b : b + 1], atol=1e-6)
            assert th.allclose(alone.score, batched.score[b : b + 1], atol=1e-5)


def test_termination_masks_later_rewards_and_bootstrap():
    dynamics = lambda s, a: s + 1.0  # noqa: E731
    value = lambda s: th.full((s.shape[0],), 100.0)  # noqa: E731
    actor = lambda s: th.zeros(s.shape[0], 1)  # noqa: E731
    start, first = th.zeros(1, 1), th.zeros(1, 1, 1, 1)
    # Terminates on the second step from s = 0: the reward of that step counts, nothing after it.
    ends = lambda s, a, s2: (th.ones(s.shape[0]), s2[:, 0] >= 2.0)  # noqa: E731
    assert imagine_returns(start, first, actor, dynamics, ends, value, 4, 0.5).item() == pytest.approx(1.0 + 0.5)
    lives = lambda s, a, s2: (th.ones(s.shape[0]), s2[:, 0] > 99)  # noqa: E731
    assert imagine_returns(start, first, actor, dynamics, lives, value, 2, 0.5).item() == pytest.approx(1.5 + 0.25 * 100)


@pytest.mark.parametrize("horizon", [1, 3])
def test_a_given_first_step_replaces_the_models_first_step(horizon):
    dynamics = lambda s, a: s + 1.0  # noqa: E731
    value = lambda s: s[:, 0] * 10.0  # noqa: E731
    actor = lambda s: th.zeros(s.shape[0], 1)  # noqa: E731
    outcome = lambda s, a, s2: (s2[:, 0], s2[:, 0] > 99)  # noqa: E731
    start, first = th.zeros(2, 1), th.zeros(2, 1, 1, 1)
    own = imagine_returns(start, first, actor, dynamics, outcome, value, horizon, 0.5)  # (2, 1)
    # The model's own first step: the same returns; another one (s1 = 5, r0 = 7, row 1 terminated): its returns.
    given = (th.ones(2, 1), th.ones(2), th.zeros(2, dtype=th.bool))
    th.testing.assert_close(imagine_returns(start, first, actor, dynamics, outcome, value, horizon, 0.5, given), own)
    other = (th.full((2, 1), 5.0), th.full((2,), 7.0), th.tensor([False, True]))
    later = sum(0.5**j * (5.0 + j) for j in range(1, horizon))  # rewards s2 = 6, 7, ... from s1 = 5
    alive = 7.0 + later + 0.5**horizon * 10.0 * (4.0 + horizon)
    returns = imagine_returns(start, first, actor, dynamics, outcome, value, horizon, 0.5, other)[:, 0]
    assert returns.tolist() == pytest.approx([alive, 7.0])
    with pytest.raises(ValueError, match="first_step needs the first action"):
        imagine_returns(start, th.zeros(2, 1, 0, 1), actor, dynamics, outcome, value, horizon, 0.5, other)


def test_bad_config_is_rejected():
    with pytest.raises(ValueError, match="n_samples"):
        PlannerConfig(n_samples=0)
    with pytest.raises(ValueError, match="temperature"):
        PlannerConfig(temperature=0.0)
    with pytest.raises(ValueError, match="sample_decay"):
        PlannerConfig(sample_decay=0.0)
    with pytest.raises(ValueError, match="sample_decay"):
        PlannerConfig(sample_decay=1.5)


@pytest.mark.parametrize("bad", [th.nan, th.inf, -th.inf])
def test_non_finite_scores_never_win_and_never_poison_the_mean(bad):
    actor, dynamics, reward, value = toy_problem()

    def nan_for_negative_actions(s, a, s2):
        r, done = never_ends(reward)(s, a, s2)
        return th.where(a[:, 0] < 0, th.full_like(r, bad), r), done

    obs = th.tensor([[0.1], [0.9]])  # optimum +1 and -0.6: the second optimum is only reachable via NaN candidates
    for greedy in (True, False):
        config = PlannerConfig(n_samples=64, n_iterations=3, horizon=1, greedy=greedy)
        result = plan(obs, actor, dynamics, nan_for_negative_actions, value, config, 0.99, th.Generator().manual_seed(0))
        assert th.isfinite(result.action).all() and th.isfinite(result.score).all()
        assert (result.action >= 0).all()


@pytest.mark.parametrize("bad", [None, th.nan, th.inf])
def test_guard_without_reading_scores_plans_the_same(bad):
    """Off the CPU the non-finite guard runs on every iteration (no read of the scores): same plans."""
    actor, dynamics, reward, value = toy_problem()

    def outcome(s, a, s2):
        r, done = never_ends(reward)(s, a, s2)
        return (r, done) if bad is None else (th.where(a[:, 0] < 0, th.full_like(r, bad), r), done)

    obs = th.tensor([[0.1], [0.9], [-0.4]])
    for greedy in (True, False):
        config = PlannerConfig(n_samples=64, n_iterations=3, horizon=2, greedy=greedy)
        noise = th.randn(3, 3, 64, 1, 1, generator=th.Generator().manual_seed(3))
        on_host = plan(obs, actor, dynamics, outcome, value, config, 0.99, None, noise=noise, read_scores=True)
        guarded = plan(obs, actor, dynamics, outcome, value, config, 0.99, None, noise=noise, read_scores=False)
        assert th.allclose(guarded.action, on_host.action, atol=1e-6)
        assert th.allclose(guarded.score, on_host.score, atol=1e-6)
        assert th.equal(guarded.greedy_switched, on_host.greedy_switched)
        if bad is not None:
            assert (guarded.action >= 0).all()


def test_sample_decay_scores_the_first_k_m_candidates_of_each_iteration():
    assert PlannerConfig(n_samples=32, n_iterations=3, sample_decay=0.5).samples_per_iteration == (32, 16, 8)
    assert PlannerConfig(n_samples=4, n_iterations=4, sample_decay=0.1).samples_per_iteration == (4, 2, 2, 2)
    assert PlannerConfig(n_samples=1, n_iterations=2, sample_decay=0.5).samples_per_iteration == (1, 1)
    assert _mean_columns((32, 16, 8), th.float32, th.device("cpu")).nonzero().flatten().tolist() == [0, 32, 48]

    actor, dynamics, reward, value = toy_problem()
    recording_reward, seen_actions, seen_rewards = recording(reward)

    config = PlannerConfig(n_samples=32, n_iterations=3, horizon=1, sample_decay=0.5, temperature=1.0, greedy=True)
    obs = th.tensor([[0.1]])
    noise = th.randn(3, 1, 32, 1, 1, generator=th.Generator().manual_seed(5))
    result = plan(obs, actor, dynamics, never_ends(recording_reward), value, config, 0.99, th.Generator(), noise=noise)
    assert [a.shape[0] for a in seen_actions] == [32, 16, 8]
    actions, rewards = th.cat(seen_actions), th.cat(seen_rewards)
    best = int(rewards.argmax())
    assert th.allclose(result.action[0], actions[best])
    assert result.greedy_switched.item() == float(best not in (0, 32, 48))
    # Noise past K_m is never used: NaN there changes nothing.
    spoiled = noise.clone()
    spoiled[1, :, 16:] = th.nan
    spoiled[2, :, 8:] = th.nan
    again = plan(obs, actor, dynamics, never_ends(reward), value, config, 0.99, th.Generator(), noise=spoiled)
    assert th.equal(again.action, result.action) and th.equal(again.score, result.score)
    # At the optimum the first mean wins: no switch.
    optimal_start = th.tensor([[TARGET]])
    at_optimum = plan(optimal_start, actor, dynamics, never_ends(reward), value, config, 0.99, th.Generator(), noise=noise)
    assert at_optimum.greedy_switched.item() == 0.0 and at_optimum.action.item() == 0.0
