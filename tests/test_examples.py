"""The notebook-style example runs start to end (with --quick budgets) and leaves a run that loads."""

import subprocess
import sys

import pytest

from smm_studio import REPO_ROOT, FMax


@pytest.mark.slow
def test_fmax_quickstart_trains_evaluates_and_loads(tmp_path):
    result = subprocess.run([sys.executable, REPO_ROOT / "examples" / "fmax_quickstart.py", "--quick",
                             "--runs-dir", tmp_path], capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert "precision" in result.stdout and "f-MAX reward of the first steps" in result.stdout
    agent = FMax.load(tmp_path / "demo")
    assert agent.env_steps >= 1920 + 960 and agent.config.horizon == 120
    assert len(agent.metrics()) >= 3
