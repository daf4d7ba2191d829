"""The rl-zoo3 harness: train / enjoy / benchmark / report as a user runs them."""

import os
import shutil
from pathlib import Path

import benchmark_scripts
import gymnasium as gym
import numpy as np
import pytest
import yaml
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback, EvalCallback, StopTrainingOnRewardThreshold
from stable_baselines3.common.monitor import Monitor

from sb3_criticpi2 import CriticPI2, RolloutEvalCallback, benchmark, enjoy, report, train
from sb3_criticpi2.zoo import ALGORITHMS, HYPERPARAMS_DIR

ENV = "InvertedPendulum-v5"
ALGOS = [*sorted(ALGORITHMS), "ddpg", "sac"]
# A few hundred steps with updates and two evaluations; the horizon-50 planners get a shorter horizon
# so the test stays quick (their yaml settings are checked in test_hyperparams).
SHORT = ["-n", "300", "--eval-freq", "150", "--eval-episodes", "2", "--n-eval-envs", "2", "--seed", "0"]
PARAMS = ["learning_starts:100", "train_freq:100", "gradient_steps:5"]


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("logs")
    for algo in ALGOS:
        extra = ["horizon:10"] if algo in ("pi2", "mpc") else []
        train.main(["--algo", algo, "--env", ENV, "-f", str(folder), *SHORT, "-params", *PARAMS, *extra])
    return folder


@pytest.mark.parametrize("algo", ALGOS)
def test_train_writes_the_zoo_layout(logs, algo):
    run = logs / algo / f"{ENV}_1"
    with np.load(run / "evaluations.npz") as data:
        # The evaluation due at 150 runs after the update that follows it, at the rollout start at 200
        # (train_freq 100; SB3's EvalCallback would score the model of 100 steps at 150), the last
        # one after the final update (RolloutEvalCallback).
        assert list(data["timesteps"]) == [200, 300]
        assert data["results"].shape == (2, 2)
    assert (run / f"{ENV}.zip").is_file()
    assert list(run.glob("*.monitor.csv"))
    config = yaml.load((run / ENV / "config.yml").read_text(), Loader=yaml.UnsafeLoader)
    assert dict(config)["learning_starts"] == 100
    assert (run / ENV / "command.txt").is_file()


def sac_updating_every_50_steps() -> SAC:
    return SAC("MlpPolicy", "Pendulum-v1", train_freq=50, gradient_steps=1, learning_starts=0, batch_size=16, seed=0)


@pytest.mark.parametrize(
    "callback_class, expected", [(RolloutEvalCallback, [(100, 2), (200, 4)]), (EvalCallback, [(100, 1), (200, 3)])]
)
def test_an_evaluation_scores_the_update_before_it(callback_class, expected, tmp_path):
    """(env steps, updates) the model holds at each evaluation: one update per 50 steps."""
    model = sac_updating_every_50_steps()
    seen = []

    class Record(BaseCallback):
        def _on_step(self) -> bool:
            seen.append((self.model.num_timesteps, self.model._n_updates))
            return True

    evaluation = callback_class(
        Monitor(gym.make("Pendulum-v1")),
        eval_freq=100,
        n_eval_episodes=1,
        callback_after_eval=Record(),
        log_path=str(tmp_path),
        verbose=0,
    )
    model.learn(200, callback=evaluation)
    assert seen == expected
    assert list(evaluation.evaluations_timesteps) == [step for step, _ in expected]


def test_a_checkpoint_holds_the_update_of_its_steps(tmp_path):
    """``--save-freq`` checkpoints at a rollout start: the model of 200 steps holds the update at 200."""
    train.main(["--algo", "criticpi2", "--env", ENV, "-f", str(tmp_path), *SHORT, "--save-freq", "100", "-params", *PARAMS])
    run = tmp_path / "criticpi2" / f"{ENV}_1"
    # Updates run after the rollouts that end at 200 and 300 steps (learning_starts 100); SB3's
    # CheckpointCallback saves inside the env step, before the update: 0 updates at 200.
    assert sorted(p.name for p in run.glob("rl_model_*")) == ["rl_model_100_steps.zip", "rl_model_200_steps.zip"]
    checkpoint = CriticPI2.load(run / "rl_model_200_steps.zip")
    assert (checkpoint.num_timesteps, checkpoint._n_updates) == (200, 5)


def test_an_evaluation_between_rollouts_runs_at_the_next_rollout_start(tmp_path):
    model = sac_updating_every_50_steps()
    evaluation = RolloutEvalCallback(
        Monitor(gym.make("Pendulum-v1")), eval_freq=75, n_eval_episodes=1, log_path=str(tmp_path), verbose=0
    )
    model.learn(200, callback=evaluation)
    assert evaluation.evaluations_timesteps == [100, 150]  # due at 75 and 150; none due at 200


def test_a_stop_request_after_an_evaluation_ends_training(tmp_path):
    model = sac_updating_every_50_steps()
    stop = StopTrainingOnRewardThreshold(reward_threshold=-np.inf)
    evaluation = RolloutEvalCallback(
        Monitor(gym.make("Pendulum-v1")),
        eval_freq=100,
        n_eval_episodes=1,
        callback_on_new_best=stop,
        log_path=str(tmp_path),
        verbose=0,
    )
    model.learn(300, callback=evaluation)
    assert evaluation.evaluations_timesteps == [100]
    assert model.num_timesteps == 101  # the next env step reads the request


def test_enjoy_runs_a_trained_agent(logs, capsys):
    enjoy.main(["--algo", "criticpi2", "--env", ENV, "-f", str(logs), "--no-render", "-n", "60"])
    assert "Loading" in capsys.readouterr().out


def test_the_yaml_noise_schedule_reaches_the_model(logs):
    # criticpi2.yml's exploration_noise: "auto" (the default entry's, inherited by InvertedPendulum's), via the
    # zoo: 0.5 falling to 0 on its 1000-step episodes, saved with the model as a schedule.
    from sb3_criticpi2 import CriticPI2

    model = CriticPI2.load(logs / "criticpi2" / f"{ENV}_1" / f"{ENV}.zip")
    assert callable(model.exploration_noise)
    assert model.exploration_noise_schedule(1.0) == pytest.approx(0.5)
    assert model.exploration_noise_schedule(0.5) == pytest.approx(0.25)


def test_finished_runs_need_the_requested_steps(logs):
    done = benchmark.finished_runs(logs)
    assert {run.algo for run in done} == set(ALGOS)
    record = done[benchmark.Run("criticpi2", ENV, 0)]
    assert record.done_timesteps >= record.n_timesteps == 300
    # A run whose model holds fewer steps than asked (e.g. stopped by Ctrl-C, which the zoo still saves) is not finished.
    assert not benchmark.is_finished(record.__class__(**{**record.__dict__, "n_timesteps": 10_000}))


def test_benchmark_skips_finished_runs(logs, capsys):
    args = ["--algos", "criticpi2", "sac", "--envs", ENV, "--seeds", "0", "1", "-f", str(logs), "-n", "300", "--dry-run"]
    benchmark.main(args)
    out = capsys.readouterr().out
    assert "skip   criticpi2 InvertedPendulum-v5 seed 0" in out and "skip   sac InvertedPendulum-v5 seed 0" in out
    assert "2 runs to do" in out and "--seed 1" in out and "--seed 0 " not in out


def test_benchmark_runs_seeds_of_one_env_at_once_each_in_its_own_folder(tmp_path, capsys):
    # Started together, two zoo runs would take the same run number and write into one folder.
    args = ["--algos", "criticpi2", "--envs", ENV, "--seeds", "0", "1", "--n-jobs", "2", "-f", str(tmp_path)]
    benchmark.main([*args, *SHORT[:2], "--eval-freq", "150", "-params", *PARAMS])
    lines = capsys.readouterr().out.splitlines()
    assert [line.split(" (")[0].split(":")[0] for line in lines[1:3]] == [
        f"start  criticpi2 {ENV} seed 0",
        f"start  criticpi2 {ENV} seed 1",
    ]  # both started before either finished
    done = benchmark.finished_runs(tmp_path)
    runs = [benchmark.Run("criticpi2", ENV, seed) for seed in (0, 1)]
    assert set(done) == set(runs)
    # Numbered as the zoo numbers them, so enjoy's --exp-id finds them.
    assert sorted(record.path.name for record in done.values()) == [f"{ENV}_1", f"{ENV}_2"]


def test_finished_runs_take_the_newest_of_a_seeds_runs(logs, tmp_path):
    older = tmp_path / "criticpi2" / f"{ENV}_1"
    shutil.copytree(logs / "criticpi2" / f"{ENV}_1", older)
    newer = tmp_path / "criticpi2" / f"{ENV}_0_ffff"  # sorts before the older one
    shutil.copytree(older, newer)
    os.utime(older / f"{ENV}.zip", (1_000_000, 1_000_000))
    assert benchmark.finished_runs(tmp_path)[benchmark.Run("criticpi2", ENV, 0)].path == newer


def test_the_suite_sets_each_envs_budget_and_evaluations(tmp_path, capsys):
    benchmark.main(["--suite", "--seeds", "0", "-f", str(tmp_path), "--dry-run"])
    lines = [line for line in capsys.readouterr().out.splitlines() if "sb3_criticpi2.train" in line]
    assert len(lines) == 2 * 6  # Critic PI2 and SAC on every suite env
    hopper = next(line for line in lines if "--algo sac --env Hopper-v5" in line)
    assert "-n 50000 --eval-freq 2500 --eval-episodes 5" in hopper
    pendulum = next(line for line in lines if "--algo criticpi2 --env Pendulum-v1" in line)
    assert "-n 10000 --eval-freq 500" in pendulum
    with pytest.raises(SystemExit, match="not in the suite"):
        benchmark.main(["--suite", "--envs", "CartPole-v1", "-f", str(tmp_path), "--dry-run"])
    with pytest.raises(SystemExit, match="give --algos and --envs"):
        benchmark.main(["-f", str(tmp_path), "--dry-run"])


def test_report_writes_figures_and_tables(logs, tmp_path):
    out = tmp_path / "results"
    report.main(["-f", str(logs), "-o", str(out), "--timing-env", ENV, "--timing-steps", "20", "--ablation-env", ENV])
    for name in (f"learning_curves_{ENV}.png", f"ablations_{ENV}.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    table = (out / "steps_to_threshold.md").read_text()
    assert all(f"| {algo} |" in table for algo in ALGOS) and "not reached" in table
    cost = (out / "planning_cost.md").read_text()
    assert all(name in cost for name in ("Critic PI2", "PI2 (H=50)", "MPC", "DDPG", "SAC"))
    assert "| Critic PI2 | 32, 32, 32 | 3 | 3 |" in cost  # the InvertedPendulum entry: 32 in every iteration
    assert "| MPC (H=50, K=1000) | 1000 | 1 | 10 |" in cost and "| SAC | - | - | - |" in cost  # horizon:10 here
    suite = (out / "suite.md").read_text()  # InvertedPendulum-v5 is a suite env
    assert f"| {ENV} | 10,000 | Critic PI2 | 1 |" in suite and f"| {ENV} | 10,000 | SAC | 1 |" in suite


def test_the_suite_table_compares_with_sacs_final_mean():
    steps = np.array([1000, 2000, 3000, 4000, 10_000])
    curves = {
        "Pendulum-v1": {
            "criticpi2": {
                0: (steps, np.array([-900, -200, -150, -160, -140.0])),
                1: (steps, np.array([-700, -300, -150, -140, -160.0])),
            },
            "sac": {0: (steps, np.array([-1200, -1000, -400, -100, -150.0]))},
        }
    }
    text, numbers = report.suite_table(curves, {"Pendulum-v1": 1.5})
    # Critic PI2's mean: -800, -250, -150, -150, -150; SAC's final mean -150 is first reached at 3,000 (<= 10,000 / 3).
    assert numbers["Pendulum-v1"]["criticpi2_reaches_sac_final"] == 3000
    assert numbers["Pendulum-v1"]["below_sac"] == [4000]  # -150 against SAC's -100 there
    assert "| Pendulum-v1 | -150.0 | 3,000 | yes | 1 of 5 | 1.50 |" in text
    assert numbers["Pendulum-v1"]["criticpi2"]["at_fractions"][0.25] == -250.0  # the last evaluation by 2,500


def test_report_on_an_empty_folder_says_so(tmp_path):
    with pytest.raises(SystemExit, match="no finished runs"):
        report.main(["-f", str(tmp_path), "-o", str(tmp_path / "out")])


# A zoo file with no entry for InvertedPendulum-v5 or Pendulum-v1, and no 'default'.
ONLY_IDP_YAML = "InvertedDoublePendulum-v5:\n  policy: MlpPolicy\n  n_timesteps: 100\n"


@pytest.mark.parametrize(
    "args, message",
    [
        (["--algo", "critcpi2", "--env", ENV], "Unknown algorithm 'critcpi2' (did you mean 'criticpi2'?)"),
        (["--algo", "criticpi2", "--env", "InvertedPendulum-v9"], "Unknown env id 'InvertedPendulum-v9'"),
        (["--algo", "criticpi2", "--env", "Pendulum-v1", "-conf", "ONLY_IDP"], "no entry for env 'Pendulum-v1'"),
        (["--algo", "criticpi2", "--env", ENV, "-params", "n_sample:4"], "'n_sample' (did you mean 'n_samples'?)"),
    ],
)
def test_train_config_errors_name_the_problem(args, message, tmp_path, tmp_path_factory):
    only_idp = tmp_path_factory.mktemp("conf") / "only_idp.yml"
    only_idp.write_text(ONLY_IDP_YAML)
    args = [str(only_idp) if a == "ONLY_IDP" else a for a in args]
    with pytest.raises(SystemExit, match=None) as info:
        train.main([*args, "-f", str(tmp_path)])
    assert message in str(info.value)
    assert not any(tmp_path.iterdir()), "nothing may be written before the configuration is checked"


def test_train_errors_name_the_yaml_file_and_key(tmp_path):
    bad = tmp_path / "bad.yml"
    bad.write_text(f"{ENV}:\n  policy: MlpPolicy\n  n_timesteps: 100\n  temprature: 0.1\n")
    with pytest.raises(SystemExit) as info:
        train.main(["--algo", "criticpi2", "--env", ENV, "-conf", str(bad), "-f", str(tmp_path / "logs")])
    assert str(bad) in str(info.value) and "'temprature' (did you mean 'temperature'?)" in str(info.value)
    bad.write_text(f"{ENV}:\n  policy: [MlpPolicy\n")
    with pytest.raises(SystemExit, match="not valid yaml") as info:
        train.main(["--algo", "criticpi2", "--env", ENV, "-conf", str(bad)])
    assert str(bad) in str(info.value)
    with pytest.raises(SystemExit, match="not found"):
        train.main(["--algo", "criticpi2", "--env", ENV, "-conf", str(tmp_path / "missing.yml")])


def test_optimize_samples_our_hyperparameters(tmp_path):
    search = ["-optimize", "--n-trials", "1", "--n-evaluations", "1", "--eval-episodes", "1", "--no-optim-plots"]
    train.main(["--algo", "criticpi2", "--env", ENV, "-f", str(tmp_path), "-n", "200", *search, "-params", *PARAMS])
    (report_csv,) = (tmp_path / "criticpi2").glob("report_*.csv")
    header = report_csv.read_text().splitlines()[0]
    assert "params_n_samples" in header and "params_horizon" in header


def test_quickstart_trains_with_the_yaml_entry(tmp_path, monkeypatch, capsys):
    # The README's main job (make train-ip), shortened, from another working directory: the package's
    # yaml entry is used, and its schedule strings are turned into schedules.
    from sb3_criticpi2 import CriticPI2, quickstart

    monkeypatch.chdir(tmp_path)
    quickstart.main(["--n-timesteps", "300", "--eval-episodes", "1", "--output", "quickstart"])
    out = capsys.readouterr().out
    assert f"hyperparameters: {HYPERPARAMS_DIR / 'criticpi2.yml'} [{ENV}]" in out and "evaluation return" in out
    assert CriticPI2.load(tmp_path / "quickstart" / "criticpi2.zip").exploration_noise_schedule(1.0) == pytest.approx(0.5)
    assert list((tmp_path / "quickstart" / "tb").iterdir())


def test_quickstart_without_an_entry_is_an_error(tmp_path):
    from sb3_criticpi2 import quickstart

    config = tmp_path / "only_idp.yml"
    config.write_text(ONLY_IDP_YAML)
    with pytest.raises(SystemExit, match=r"no entry for env 'InvertedPendulum-v5' \(nor 'default'\)"):
        quickstart.main(["-conf", str(config), "--output", str(tmp_path / "out")])
    with pytest.raises(SystemExit, match="not found"):
        quickstart.main(["-conf", str(tmp_path / "missing.yml"), "--output", str(tmp_path / "out")])
    assert not (tmp_path / "out").exists(), "nothing may be written before the configuration is checked"


def test_train_finds_the_shipped_yaml_from_any_folder(tmp_path, monkeypatch):
    from sb3_criticpi2.zoo import register

    register()
    monkeypatch.chdir(tmp_path)
    argv = train.prepare_arguments(["--algo", "criticpi2", "--env", ENV])
    assert argv[argv.index("-conf") + 1] == str(HYPERPARAMS_DIR / "criticpi2.yml")
    assert HYPERPARAMS_DIR.parent == Path(train.__file__).parent  # inside the package, shipped in the wheel


def _sample_efficiency():
    return benchmark_scripts.load("sample_efficiency")


def test_sample_efficiency_passes_its_overrides_to_the_zoo_as_given():
    import argparse

    from rl_zoo3.utils import StoreDict

    sample_efficiency = _sample_efficiency()
    overrides = sample_efficiency.parse_overrides(
        ["exploration_noise:lin_0.5", "policy_kwargs:{'compile_planner': True}", "horizon:10"]
    )
    parser = argparse.ArgumentParser()
    parser.add_argument("-params", nargs="+", action=StoreDict)
    assert parser.parse_args(["-params", *sample_efficiency.zoo_params(overrides)]).params == {
        "exploration_noise": "lin_0.5",
        "policy_kwargs": {"compile_planner": True},
        "horizon": 10,
    }


def test_sample_efficiency_reads_the_harness_runs(logs):
    sample_efficiency = _sample_efficiency()
    (result,) = sample_efficiency.collect_results(str(logs), "criticpi2", [ENV], [0])
    assert result["steps"] == [200, 300] and len(result["returns"]) == 2
    with pytest.raises(SystemExit, match="no finished criticpi2 run of InvertedPendulum-v5 seed 1"):
        sample_efficiency.collect_results(str(logs), "criticpi2", [ENV], [0, 1])
