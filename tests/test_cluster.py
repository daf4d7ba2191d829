"""The benchmark on Ray and a tuning study shared by several workers (the ``ray`` extra)."""

import subprocess
import sys
from pathlib import Path

import pytest

from sb3_criticpi2 import benchmark

ENV = "InvertedPendulum-v5"
SHORT = ["-n", "300", "--eval-freq", "150", "--eval-episodes", "2", "--n-eval-envs", "2"]
PARAMS = ["-params", "learning_starts:100", "train_freq:100", "gradient_steps:5"]


@pytest.fixture(scope="module")
def ray_cluster():
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


def test_a_matrix_runs_on_ray_and_resumes(ray_cluster, tmp_path, capsys):
    args = ["--backend", "ray", "--algos", "criticpi2", "sac", "--envs", ENV, "--seeds", "0", "1", "-f", str(tmp_path)]
    benchmark.main([*args, *SHORT, *PARAMS])
    out = capsys.readouterr().out
    assert "4 runs to do, as Ray tasks" in out and out.count("done   ") == 4, out
    done = benchmark.finished_runs(tmp_path)
    assert set(done) == {benchmark.Run(a, ENV, s) for a in ("criticpi2", "sac") for s in (0, 1)}
    # Each run has a folder of its own (rl-zoo3's --uuid), in the zoo layout, with the usual per-run log.
    assert len({record.path for record in done.values()}) == 4
    for record in done.values():
        assert record.path.name.startswith(f"{ENV}_") and (record.path / "evaluations.npz").is_file()
        assert (tmp_path / "benchmark" / f"{record.algo}_{ENV}_seed{record.seed}.log").is_file()

    benchmark.main([*args, *SHORT, *PARAMS])
    out = capsys.readouterr().out
    assert "0 runs to do" in out and out.count("skip   ") == 4, out


def test_a_failing_cell_is_named_and_the_others_finish(ray_cluster, tmp_path, capsys):
    from sb3_criticpi2.ray_runner import run_matrix_ray

    runs = [benchmark.Run("criticpi2", ENV, 0), benchmark.Run("criticpi2", ENV, 1)]

    def command(run: benchmark.Run) -> list[str]:
        bad = ["-params", "temprature:0.1"] if run.seed == 1 else PARAMS
        return benchmark.train_command(run, str(tmp_path), None, [*SHORT, "--uuid", *bad])

    status = run_matrix_ray(runs, command, tmp_path / "benchmark")
    out = capsys.readouterr().out
    assert status[runs[0]] == 0 and status[runs[1]] != 0
    assert f"FAILED criticpi2 {ENV} seed 1" in out and "'temprature' (did you mean 'temperature'?)" in out
    assert set(benchmark.finished_runs(tmp_path)) == {runs[0]}


def test_ray_backend_without_ray_says_how_to_get_it(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray now raises ImportError
    with pytest.raises(SystemExit, match=r'pip install "sb3-criticpi2\[ray\]"'):
        benchmark.main(["--backend", "ray", "--algos", "sac", "--envs", ENV, "--seeds", "0", "-f", str(tmp_path), *SHORT])


def test_address_needs_the_ray_backend(tmp_path):
    with pytest.raises(SystemExit, match="need --backend ray"):
        benchmark.main(["--address", "auto", "--algos", "sac", "--envs", ENV, "-f", str(tmp_path)])


def test_two_workers_fill_one_journal_study(tmp_path):
    optuna = pytest.importorskip("optuna")
    storage = tmp_path / "study.log"
    worker = [
        sys.executable, "-m", "sb3_criticpi2.train", "--algo", "criticpi2", "--env", ENV, "-n", "200",
        "-optimize", "--storage", str(storage), "--study-name", "shared", "--n-trials", "2",
        "--n-evaluations", "1", "--eval-episodes", "1", "--no-optim-plots", "-f", str(tmp_path / "logs"), *PARAMS,
    ]  # fmt: skip
    workers = [subprocess.Popen(worker, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True) for _ in range(2)]
    outputs = [w.communicate(timeout=300)[0] for w in workers]
    assert all(w.returncode == 0 for w in workers), outputs[0][-2000:] + outputs[1][-2000:]
    backend = optuna.storages.journal.JournalFileBackend(str(storage))
    study = optuna.load_study(study_name="shared", storage=optuna.storages.JournalStorage(backend))
    numbers = [t.number for t in study.trials]
    assert sorted(numbers) == [0, 1, 2, 3]  # 2 trials per worker, numbered once each across both
    assert all(t.state.is_finished() for t in study.trials)
    assert all("n_samples" in t.params and "horizon" in t.params for t in study.trials)  # our search space
    assert Path(tmp_path / "logs" / "criticpi2").is_dir()


def test_ctrl_c_cancels_the_unfinished_runs(ray_cluster, tmp_path, monkeypatch, capsys):
    from sb3_criticpi2.ray_runner import run_matrix_ray

    cancelled = []
    monkeypatch.setattr(ray_cluster, "wait", lambda refs, num_returns: (_ for _ in ()).throw(KeyboardInterrupt))
    monkeypatch.setattr(ray_cluster, "cancel", lambda ref, force: cancelled.append(ref))
    runs = [benchmark.Run("sac", ENV, seed) for seed in (0, 1, 2)]
    with pytest.raises(KeyboardInterrupt):
        run_matrix_ray(runs, lambda run: [sys.executable, "-c", "pass"], tmp_path / "benchmark")
    assert len(cancelled) == 3 and "cancelled 3 unfinished run(s)" in capsys.readouterr().out
