"""
Our algorithms in rl-zoo3: names, hyperparameter samplers for ``-optimize``, and checks of a
hyperparameter file before the zoo builds anything.

Names (``--algo``):

- ``criticpi2``: :class:`~sb3_criticpi2.CriticPI2`
- ``pi2``: :class:`~sb3_criticpi2.PI2` (horizon-50 open-loop PI2, Monte Carlo scoring)
- ``mpc``: :class:`~sb3_criticpi2.MPC` (random shooting, horizon 50, K = 1000)
- ``criticpi2_nocritic``, ``criticpi2_greedy``, ``criticpi2_noactor``: the ablations of the paper's
  Fig. 4, :class:`~sb3_criticpi2.CriticPI2` with ``use_critic`` off, ``greedy`` on (the paper's
  keep-best, off by default) or ``train_actor`` off in their ``hyperparams/<name>.yml``
- ``ddpg``, ``sac`` and every other algorithm of rl-zoo3 stay as they are.
"""

import difflib
import inspect
import os
from pathlib import Path
from typing import Any

import optuna
import torch as th
import yaml
from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_criticpi2.baselines import MPC, PI2
from sb3_criticpi2.criticpi2 import CriticPI2

ALGORITHMS: dict[str, type[BaseAlgorithm]] = {
    "criticpi2": CriticPI2,
    "pi2": PI2,
    "mpc": MPC,
    "criticpi2_nocritic": CriticPI2,
    "criticpi2_greedy": CriticPI2,
    "criticpi2_noactor": CriticPI2,
}

# Keys of a zoo hyperparameter entry that the ExperimentManager consumes itself (not constructor arguments).
ZOO_KEYS = frozenset(
    {
        "n_timesteps",
        "n_envs",
        "normalize",
        "normalize_kwargs",
        "frame_stack",
        "env_wrapper",
        "vec_env_wrapper",
        "callback",
        "env_kwargs",
        "monitor_kwargs",
        "noise_type",
        "noise_std",
    }
)

# The hyperparameter files ship inside the package (as rl-zoo3 ships its own); the checkout's top-level
# ``hyperparams`` is a link to this folder.
HYPERPARAMS_DIR = Path(__file__).resolve().parent / "hyperparams"

# Our constructor arguments that take a schedule, written in a zoo file as rl-zoo3 writes them for
# ``learning_rate`` (``lin_0.5``: 0.5 falling linearly to 0 over the run).
SCHEDULE_KEYS = ("exploration_noise", "recent_fraction")


def preprocess_schedules(hyperparams: dict[str, Any]) -> dict[str, Any]:
    """
    rl-zoo3's schedule conversion (``learning_rate`` and its other keys), extended to ours.

    :param hyperparams: one env's entry
    :return: the entry with ``lin_<value>`` strings replaced by rl-zoo3's linear schedules
        (``exploration_noise: auto``, the default from the episode limit, stays a string)
    """
    from rl_zoo3.exp_manager import ExperimentManager
    from rl_zoo3.utils import SimpleLinearSchedule

    hyperparams = _zoo_preprocess_schedules(ExperimentManager)(hyperparams)
    for key in SCHEDULE_KEYS:
        value = hyperparams.get(key)
        if isinstance(value, str) and (key, value) != ("exploration_noise", "auto"):
            kind, _, initial = value.partition("_")
            try:
                hyperparams[key] = SimpleLinearSchedule(float(initial))
            except ValueError:
                kind = ""
            if kind != "lin":
                raise ValueError(f"{key}: expected a number or 'lin_<initial value>' (e.g. 'lin_0.5'), got {value!r}")
    return hyperparams


def _zoo_preprocess_schedules(manager: type) -> Any:
    """:return: rl-zoo3's own schedule conversion, also once :func:`register` has replaced it by ours."""
    return getattr(manager, "_zoo_preprocess_schedules", manager._preprocess_schedules)


def _sample_shared(trial: optuna.Trial) -> dict[str, Any]:
    """The model-learning and exploration knobs every planner shares."""
    return {
        "learning_rate": trial.suggest_float("learning_rate", 1e-4, 3e-3, log=True),
        "exploration_noise": trial.suggest_float("exploration_noise", 0.0, 0.3),
    }


def sample_criticpi2_params(trial: optuna.Trial, n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
    """
    Optuna search space of Critic PI2 (and its ablations) for rl-zoo3's ``-optimize``.

    :param trial: the optuna trial
    :param n_actions: action dimension (unused)
    :param n_envs: number of envs (unused)
    :param additional_args: zoo extras (unused)
    :return: constructor arguments
    """
    return {
        **_sample_shared(trial),
        "gradient_steps": trial.suggest_categorical("gradient_steps", [100, 250, 500]),
        "tau": trial.suggest_float("tau", 1e-3, 5e-2, log=True),
        "n_samples": trial.suggest_categorical("n_samples", [32, 64, 128, 256]),
        "horizon": trial.suggest_int("horizon", 1, 5),
        "temperature": trial.suggest_float("temperature", 0.02, 1.0, log=True),
        "init_std": trial.suggest_float("init_std", 0.1, 1.0),
    }


def sample_pi2_params(trial: optuna.Trial, n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
    """
    Optuna search space of the PI2 baseline.

    :param trial: the optuna trial
    :param n_actions: action dimension (unused)
    :param n_envs: number of envs (unused)
    :param additional_args: zoo extras (unused)
    :return: constructor arguments
    """
    return {
        **_sample_shared(trial),
        "n_samples": trial.suggest_categorical("n_samples", [64, 128, 256]),
        "temperature": trial.suggest_float("temperature", 0.02, 1.0, log=True),
        "init_std": trial.suggest_float("init_std", 0.1, 1.0),
    }


def sample_mpc_params(trial: optuna.Trial, n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
    """
    Optuna search space of the random-shooting MPC baseline.

    :param trial: the optuna trial
    :param n_actions: action dimension (unused)
    :param n_envs: number of envs (unused)
    :param additional_args: zoo extras (unused)
    :return: constructor arguments
    """
    return {
        **_sample_shared(trial),
        "n_samples": trial.suggest_categorical("n_samples", [250, 500, 1000]),
        "horizon": trial.suggest_categorical("horizon", [10, 25, 50]),
    }


SAMPLERS = {
    "criticpi2": sample_criticpi2_params,
    "pi2": sample_pi2_params,
    "mpc": sample_mpc_params,
    "criticpi2_nocritic": sample_criticpi2_params,
    "criticpi2_greedy": sample_criticpi2_params,
    "criticpi2_noactor": sample_criticpi2_params,
}


def _identity(params: dict[str, Any]) -> dict[str, Any]:
    return dict(params)


def register() -> None:
    """
    Add our algorithms and their samplers to rl-zoo3's shared tables (train, enjoy, record_video), and
    our schedule keys (:data:`SCHEDULE_KEYS`) to its ExperimentManager's conversion of ``lin_`` strings.

    The ExperimentManager's evaluations (``--eval-freq``) and checkpoints (``--save-freq``) then run at
    the start of a rollout, after the update of the steps before them
    (:class:`~sb3_criticpi2.callbacks.RolloutEvalCallback`,
    :class:`~sb3_criticpi2.callbacks.RolloutCheckpointCallback`), for every algorithm it trains: the
    evaluation at step ``t`` scores the model trained on the first ``t`` steps, and the checkpoint of
    step ``t`` is that model.
    """
    from rl_zoo3 import exp_manager, hyperparams_opt, utils
    from rl_zoo3.exp_manager import ExperimentManager

    from sb3_criticpi2.callbacks import RolloutCheckpointCallback, RolloutEvalCallback

    utils.ALGOS.update(ALGORITHMS)
    exp_manager.EvalCallback = RolloutEvalCallback  # type: ignore[misc]
    exp_manager.CheckpointCallback = RolloutCheckpointCallback  # type: ignore[misc]
    if not hasattr(ExperimentManager, "_zoo_preprocess_schedules"):
        ExperimentManager._zoo_preprocess_schedules = staticmethod(ExperimentManager._preprocess_schedules)
        ExperimentManager._preprocess_schedules = staticmethod(preprocess_schedules)
    hyperparams_opt.HYPERPARAMS_SAMPLER.update(SAMPLERS)
    hyperparams_opt.HYPERPARAMS_CONVERTER.update({name: _identity for name in SAMPLERS})


def default_config(algo: str) -> str | None:
    """
    :param algo: algorithm name
    :return: the package's ``hyperparams/<algo>.yml`` (:data:`HYPERPARAMS_DIR`); None if it ships none
        (rl-zoo3's own algorithms other than ``ddpg`` and ``sac``: the zoo's file serves them)
    """
    path = HYPERPARAMS_DIR / f"{algo}.yml"
    return str(path) if path.is_file() else None


def constructor_arguments(algo_class: type[BaseAlgorithm]) -> set[str]:
    """
    :param algo_class: an SB3 algorithm class
    :return: the keyword arguments its constructor (and those of its bases it forwards to) accepts
    """
    names: set[str] = set()
    for cls in algo_class.__mro__:
        if cls is BaseAlgorithm or not issubclass(cls, BaseAlgorithm):
            break
        params = inspect.signature(cls.__init__).parameters
        names |= {n for n, p in params.items() if p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)}
        if not any(p.kind == p.VAR_KEYWORD for p in params.values()):
            break
    return names - {"self", "env", "_init_setup_model"}


def load_hyperparams(path: str) -> dict[str, Any]:
    """
    Read a zoo hyperparameter file, with errors that name it.

    :param path: the yaml file
    :return: its content (env id -> hyperparameters)
    """
    if not os.path.isfile(path):
        raise FileNotFoundError(f"Hyperparameter file {path!r} not found")
    try:
        with open(path) as f:
            content = yaml.safe_load(f)
    except yaml.YAMLError as e:
        raise ValueError(f"Hyperparameter file {path!r} is not valid yaml: {e}") from e
    if not isinstance(content, dict) or not all(isinstance(v, dict) for v in content.values()):
        raise ValueError(
            f"Hyperparameter file {path!r} must map env ids to dicts of hyperparameters (rl-zoo3 format), "
            f"got {type(content).__name__}"
        )
    return content


def hyperparams_entry(content: dict[str, Any], env_id: str, source: str) -> tuple[str, dict[str, Any]]:
    """
    The entry a zoo run on ``env_id`` uses: the env's own, else ``default`` (as rl-zoo3 picks it).

    :param content: a hyperparameter file's content (see :func:`load_hyperparams`)
    :param env_id: gymnasium env id
    :param source: the file, for the message
    :return: the entry's key and its hyperparameters
    """
    key = env_id if env_id in content else "default" if "default" in content else None
    if key is None:
        raise ValueError(f"{source}: no entry for env {env_id!r} (nor 'default'); entries: {sorted(content)}")
    return key, content[key]


def check_hyperparams(algo: str, algo_class: type[BaseAlgorithm], hyperparams: dict[str, Any], source: str) -> None:
    """
    Fail on a key that is neither a constructor argument of the algorithm nor one rl-zoo3 consumes.

    :param algo: algorithm name, for the message
    :param algo_class: its class
    :param hyperparams: one env's entry (after command-line overrides)
    :param source: where the entry came from, for the message (file and env id)
    """
    valid = constructor_arguments(algo_class) | ZOO_KEYS
    unknown = sorted(set(hyperparams) - valid)
    if unknown:
        hints = []
        for key in unknown:
            close = difflib.get_close_matches(key, sorted(valid), n=1)
            hints.append(f"{key!r}" + (f" (did you mean {close[0]!r}?)" if close else ""))
        raise ValueError(
            f"{source}: unknown hyperparameter(s) {', '.join(hints)} for {algo} ({algo_class.__name__}); "
            f"expected constructor arguments of {algo_class.__name__} or rl-zoo3 keys {sorted(ZOO_KEYS)}"
        )
    if "policy" not in hyperparams:
        raise ValueError(f"{source}: missing key 'policy' (e.g. policy: 'MlpPolicy')")


def check_config(
    algo: str, env_id: str, config: str, overrides: dict[str, Any] | None = None, n_timesteps_given: bool = False
) -> None:
    """
    Check the hyperparameters a zoo run will use, before any env or model is built: the file parses,
    has an entry for the env (or ``default``), and every key is valid for the algorithm.

    :param algo: algorithm name (a key of rl-zoo3's ``ALGOS`` once :func:`register` ran)
    :param env_id: gymnasium env id
    :param config: the yaml file
    :param overrides: ``-params`` given on the command line
    :param n_timesteps_given: whether ``-n`` sets the budget (else the entry must)
    """
    from rl_zoo3.utils import ALGOS

    if algo not in ALGOS:
        close = difflib.get_close_matches(algo, sorted(ALGOS), n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ValueError(f"Unknown algorithm {algo!r}{hint}; choose from {sorted(ALGOS)}")
    if not config.endswith((".yml", ".yaml")):
        return  # python configs are the zoo's business
    key, entry = hyperparams_entry(load_hyperparams(config), env_id, config)
    check_hyperparams(algo, ALGOS[algo], entry, f"{config} [{key}]")
    if overrides:
        check_hyperparams(algo, ALGOS[algo], {**entry, **overrides}, "-params")
    if "n_timesteps" not in entry and not n_timesteps_given:
        raise ValueError(f"{config} [{key}]: missing key 'n_timesteps' (the run's env steps), and no -n given")


def model_arguments(
    algo: str, env_id: str, config: str | None = None, overrides: dict[str, Any] | None = None
) -> tuple[dict[str, Any], int | None, str]:
    """
    The constructor arguments a zoo run of ``algo`` on ``env_id`` would build its model with, for code
    that builds the model itself (the quickstart, the benchmark scripts).

    :param algo: one of :data:`ALGORITHMS`
    :param env_id: gymnasium env id
    :param config: the yaml file (default: the package's, :func:`default_config`)
    :param overrides: constructor arguments that replace the entry's
    :return: keyword arguments for the algorithm's class (rl-zoo3's keys removed, ``lin_`` schedules
        built as rl-zoo3 builds them), the entry's ``n_timesteps`` (None if it has none) and the
        entry's name (``file [key]``)
    """
    path = config or default_config(algo)
    if path is None:
        raise FileNotFoundError(f"No hyperparameter file for algorithm {algo!r} in {HYPERPARAMS_DIR}")
    key, entry = hyperparams_entry(load_hyperparams(path), env_id, path)
    source = f"{path} [{key}]"
    params = {**entry, **(overrides or {})}
    check_hyperparams(algo, ALGORITHMS[algo], params, source + (" with overrides" if overrides else ""))
    n_timesteps = params.pop("n_timesteps", None)
    for zoo_key in ("policy", "n_envs"):
        params.pop(zoo_key, None)
    if isinstance(params.get("train_freq"), list):
        params["train_freq"] = tuple(params["train_freq"])
    for kwargs_key in ("policy_kwargs", "replay_buffer_kwargs"):
        if isinstance(params.get(kwargs_key), str):  # Python source in the yaml, read as rl-zoo3 reads it
            params[kwargs_key] = eval(params[kwargs_key], {"nn": th.nn, "th": th, "torch": th})
    return preprocess_schedules(params), None if n_timesteps is None else int(float(n_timesteps)), source
