"""Critic PI2 on a CUDA device: learning, planning, the planner's generators, save and load across devices."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th

from sb3_criticpi2 import MPC, PI2, CriticPI2
from sb3_criticpi2.planner import draw_noise, plan
from sb3_criticpi2.planning_networks import bf16_training_pays

pytestmark = pytest.mark.skipif(not th.cuda.is_available(), reason="needs a CUDA device")

FAST = dict(learning_starts=100, train_freq=100, gradient_steps=20, batch_size=64)


def test_learns_and_plans_on_cuda(tmp_path):
    model = CriticPI2("MlpPolicy", "InvertedPendulum-v5", seed=0, device="cuda", **FAST)
    model.learn(400)
    assert next(model.policy.parameters()).device.type == "cuda"
    assert model.policy.generator.device.type == "cuda"
    assert model.bf16_training == "auto" and model.bf16_training_active is False  # oneDNN is a CPU library
    obs = model.get_env().reset()
    action, _ = model.predict(obs, deterministic=True)
    again, _ = model.predict(obs, deterministic=True)
    assert action.shape == (1, 1) and np.array_equal(action, again)

    model.save(tmp_path / "model")
    on_cpu = CriticPI2.load(tmp_path / "model", device="cpu")
    assert on_cpu.policy.generator.device.type == "cpu"
    assert on_cpu.bf16_training_active is bf16_training_pays(th.device("cpu"))
    # The same weights plan nearly the same action from the same noise on either device.
    assert np.allclose(on_cpu.predict(obs, deterministic=True)[0], action, atol=1e-3)
    back = CriticPI2.load(tmp_path / "model", device="cuda")
    back.learn(200, reset_num_timesteps=False)


@pytest.mark.parametrize("algo", [CriticPI2, PI2, MPC])
@pytest.mark.parametrize("n_envs", [1, 16])
def test_cuda_plans_match_cpu_plans(algo, n_envs):
    cpu = algo("MlpPolicy", "InvertedDoublePendulum-v5", seed=0, device="cpu", policy_kwargs=dict(bf16_planning=False))
    gpu = algo("MlpPolicy", "InvertedDoublePendulum-v5", seed=0, device="cuda")
    gpu.policy.load_state_dict(cpu.policy.state_dict())
    env = gym.make("InvertedDoublePendulum-v5")
    obs = th.as_tensor(np.stack([env.reset(seed=i)[0] for i in range(n_envs)]), dtype=th.float32)
    config = cpu.policy.planner_config
    noise = draw_noise(config, n_envs, 1, th.Generator().manual_seed(0), th.float32, th.device("cpu"))
    results = []
    for model, device in ((cpu, "cpu"), (gpu, "cuda")):
        policy = model.policy
        with th.inference_mode():
            nets = policy.planning_networks()
            results.append(
                plan(
                    obs.to(device),
                    nets.actor,
                    nets.dynamics,
                    policy.outcome,
                    nets.value,
                    config,
                    policy.gamma,
                    None,
                    noise=noise.to(device),
                )
            )
    assert th.allclose(results[1].action.cpu(), results[0].action, atol=1e-4)


def test_bf16_planning_is_refused_on_cuda():
    with pytest.raises(ValueError, match="bf16_planning=True"):
        CriticPI2("MlpPolicy", "InvertedPendulum-v5", device="cuda", policy_kwargs=dict(bf16_planning=True))


def test_bf16_training_is_refused_on_cuda():
    with pytest.raises(ValueError, match="bf16_training=True is a setting of oneDNN"):
        CriticPI2("MlpPolicy", "InvertedPendulum-v5", device="cuda", bf16_training=True)


def test_a_model_saved_with_bf16_training_loads_onto_cuda_only_without_it(tmp_path):
    CriticPI2("MlpPolicy", "InvertedPendulum-v5", device="cpu", bf16_training=True).save(tmp_path / "model")
    with pytest.raises(ValueError, match="bf16_training=True is a setting of oneDNN"):
        CriticPI2.load(tmp_path / "model", device="cuda")
    assert CriticPI2.load(tmp_path / "model", device="cuda", bf16_training=False).bf16_training is False
