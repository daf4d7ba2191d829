import inspect

import pytest
import torch as th
import yaml

from sb3_criticpi2 import CriticPI2
from sb3_criticpi2.zoo import ALGORITHMS, HYPERPARAMS_DIR, check_config, hyperparams_entry, register

ENVS = ("InvertedPendulum-v5", "InvertedDoublePendulum-v5", "Reacher-v5", "Hopper-v5")  # the envs with entries
FILES = sorted(HYPERPARAMS_DIR.glob("*.yml"))
# ablation -> (the switch, its value there); criticpi2.yml has the other value
ABLATED = {
    "criticpi2_nocritic": ("use_critic", False),
    "criticpi2_greedy": ("greedy", True),
    "criticpi2_noactor": ("train_actor", False),
}


def test_there_is_a_file_for_every_algorithm():
    assert {p.stem for p in FILES} == set(ALGORITHMS) | {"ddpg", "sac"}


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.name)
def test_every_file_parses_and_every_key_is_valid(path):
    register()
    for env_id in ENVS:
        check_config(path.stem, env_id, str(path))  # raises on an unknown key or a missing entry


def with_zoo_schedules(params: dict) -> dict:
    """``params`` with its ``lin_<value>`` strings turned into schedules, as the zoo turns them (other values kept)."""
    from sb3_criticpi2.zoo import preprocess_schedules

    strings = {k: v for k, v in params.items() if isinstance(v, str) and v.startswith("lin_")}
    return {**params, **preprocess_schedules(strings)}


def comparable(value):
    """A schedule as its values over the progress remaining (two schedule objects never compare equal)."""
    return tuple(value(p) for p in (1.0, 0.75, 0.5, 0.25, 0.0)) if callable(value) else value


def test_criticpi2_yaml_defaults_equal_the_class_defaults():
    config = yaml.safe_load((HYPERPARAMS_DIR / "criticpi2.yml").read_text())
    signature = inspect.signature(CriticPI2.__init__).parameters
    for key, value in with_zoo_schedules(config["default"]).items():
        if key not in ("policy", "n_timesteps"):
            assert comparable(signature[key].default) == pytest.approx(comparable(value)), key


def effective_arguments(algo: str, env_id: str) -> dict:
    """Constructor arguments a zoo run of ``algo`` on ``env_id`` ends up with (schedules as their values)."""
    signature = inspect.signature(ALGORITHMS[algo].__init__).parameters
    arguments = {k: p.default for k, p in signature.items() if p.default is not inspect.Parameter.empty}
    path = HYPERPARAMS_DIR / f"{algo}.yml"
    _, entry = hyperparams_entry(yaml.safe_load(path.read_text()), env_id, str(path))  # as the zoo picks it
    arguments.update({k: v for k, v in entry.items() if k != "n_timesteps"})
    return {k: comparable(v) for k, v in with_zoo_schedules(arguments).items()}


@pytest.mark.parametrize("ablation", sorted(ABLATED))
@pytest.mark.parametrize("env_id", (*ENVS, "HalfCheetah-v5"))  # the last: any env without an entry
def test_each_ablation_is_criticpi2_with_one_switch_off(ablation, env_id):
    reference, ablated = effective_arguments("criticpi2", env_id), effective_arguments(ablation, env_id)
    key, value = ABLATED[ablation]
    assert reference[key] is (not value) and ablated[key] is value
    assert {k: v for k, v in ablated.items() if k != key} == {k: v for k, v in reference.items() if k != key}


def test_schedules_in_a_zoo_file():
    # "lin_0.5" is turned into rl-zoo3's linear schedule, by our function and, after register(), by the zoo's.
    from rl_zoo3.exp_manager import ExperimentManager

    from sb3_criticpi2.zoo import preprocess_schedules

    register()
    for convert in (preprocess_schedules, ExperimentManager._preprocess_schedules):
        params = convert({"exploration_noise": "lin_0.5", "recent_fraction": "lin_0.75", "learning_rate": "lin_0.001"})
        assert params["exploration_noise"](1.0) == pytest.approx(0.5)
        assert params["exploration_noise"](0.5) == pytest.approx(0.25)
        assert params["recent_fraction"](0.5) == pytest.approx(0.375)
        assert params["learning_rate"](0.5) == pytest.approx(5e-4)  # the zoo's own keys still work
        assert convert({"exploration_noise": 0.1})["exploration_noise"] == 0.1
        assert convert({"exploration_noise": "auto"})["exploration_noise"] == "auto"  # the class resolves it
    with pytest.raises(ValueError, match=r"exploration_noise.*'cos_0\.5'"):
        preprocess_schedules({"exploration_noise": "cos_0.5"})
    with pytest.raises(ValueError, match=r"recent_fraction.*'auto'"):
        preprocess_schedules({"recent_fraction": "auto"})  # "auto" is exploration_noise's only
    with pytest.raises(ValueError, match=r"exploration_noise.*preprocess_schedules"):
        CriticPI2("MlpPolicy", "InvertedPendulum-v5", exploration_noise="lin_0.5")


@pytest.mark.parametrize("env_id", ENVS)
def test_each_criticpi2_entry_builds_a_model(env_id):
    # The yaml as the zoo and the benchmarks read it: every value (schedules and policy_kwargs included) is accepted.
    from sb3_criticpi2.zoo import model_arguments

    params, _, _ = model_arguments("criticpi2", env_id)
    model = CriticPI2("MlpPolicy", env_id, **params)
    expected = {  # noise at the start, recent fraction, discount, termination head, horizon
        "InvertedPendulum-v5": (0.5, 0.5, 0.99, None, 3),
        "InvertedDoublePendulum-v5": (0.5, 0.5, 0.99, None, 3),  # the class defaults' noise
        "Reacher-v5": (0.125, 0.5, 0.9, [256, 256, 1], 10),  # 50-step episodes; its entry's horizon
        "Hopper-v5": (0.5, 0.5, 0.995, [128, 128, 1], 3),  # its entry's narrower reward and termination heads
    }[env_id]
    heads = model.policy.reward_model
    widths = None if heads is None else [m.out_features for m in heads.termination_net if isinstance(m, th.nn.Linear)]
    got = (model.exploration_noise_schedule(1.0), model.recent_fraction_schedule(1.0), model.gamma)
    assert got == pytest.approx(expected[:3]) and widths == expected[3]
    assert model.policy.planner_config.horizon == expected[4]
    imagined_steps = {"InvertedDoublePendulum-v5": 5, "Reacher-v5": 3}.get(env_id, 0)  # value_expansion
    assert model.value_expansion == imagined_steps


def test_policy_kwargs_written_as_python_in_a_yaml_reach_the_model(tmp_path):
    # rl-zoo3 reads a policy_kwargs string as Python; the quickstart and the benchmark scripts must too.
    from sb3_criticpi2.zoo import model_arguments

    path = tmp_path / "criticpi2.yml"
    path.write_text(
        "Pendulum-v1:\n  policy: MlpPolicy\n  n_timesteps: 1000\n"
        '  policy_kwargs: "dict(net_arch=dict(reward=[64, 64]), activation_fn=nn.Tanh)"\n'
    )
    params, _, _ = model_arguments("criticpi2", "Pendulum-v1", config=str(path))
    model = CriticPI2("MlpPolicy", "Pendulum-v1", **params)
    layers = model.policy.reward_model.reward_net
    assert [m.out_features for m in layers if isinstance(m, th.nn.Linear)] == [64, 64, 1]
    assert isinstance(layers[1], th.nn.Tanh)
