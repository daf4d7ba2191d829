import json
import subprocess
from pathlib import Path

import pytest
import torch as th

from sb3_criticpi2.provenance import run_record, write_results


def test_a_results_file_says_what_produced_it(tmp_path):
    write_results(tmp_path / "out" / "r.json", {"rows": [1, 2]})
    content = json.loads((tmp_path / "out" / "r.json").read_text())
    assert content["rows"] == [1, 2]
    record = content["provenance"]
    assert set(record) >= {"command", "commit", "date", "cpu", "cpu_family", "cpu_capability", "amx", "torch", "threads"}
    assert record["torch"] == th.__version__ and record["threads"] == th.get_num_threads()
    assert record["date"].endswith("+00:00")
    assert record["cpu_capability"] == th.backends.cpu.get_cpu_capability()


def test_the_commit_is_the_checkout_head():
    repo = Path(__file__).resolve().parent.parent
    try:
        head = subprocess.run(["git", "rev-parse", "--short=12", "HEAD"], cwd=repo, capture_output=True, text=True, check=True)
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    assert run_record()["commit"].removesuffix("-dirty") == head.stdout.strip()


def test_results_cannot_overwrite_the_provenance(tmp_path):
    with pytest.raises(ValueError, match="provenance"):
        write_results(tmp_path / "r.json", {"provenance": "mine"})
    assert not (tmp_path / "r.json").exists()
