import inspect
from pathlib import Path

import yaml

from sb3_criticpi2 import CriticPI2

HYPERPARAMS = Path(__file__).resolve().parent.parent / "hyperparams" / "criticpi2.yml"
ZOO_KEYS = {"n_timesteps", "policy", "n_envs", "normalize", "env_wrapper", "frame_stack", "callback"}


def test_every_key_is_an_argument_of_criticpi2():
    config = yaml.safe_load(HYPERPARAMS.read_text())
    assert {"InvertedPendulum-v5", "InvertedDoublePendulum-v5"} <= set(config)
    arguments = set(inspect.signature(CriticPI2.__init__).parameters) - {"self"}
    for env_id, params in config.items():
        unknown = set(params) - arguments - ZOO_KEYS
        assert not unknown, f"{HYPERPARAMS.name}[{env_id}]: not CriticPI2 arguments: {sorted(unknown)}"


def test_yaml_defaults_equal_the_class_defaults():
    config = yaml.safe_load(HYPERPARAMS.read_text())
    signature = inspect.signature(CriticPI2.__init__).parameters
    for key, value in config["default"].items():
        if key in signature and key not in ZOO_KEYS:
            assert signature[key].default == value, key
