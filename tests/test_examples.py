"""The examples run as a user runs them (tiny budgets)."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _run(*args: str) -> str:
    result = subprocess.run([sys.executable, *args], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    return result.stdout


def test_quickstart_then_adapt_new_task(tmp_path):
    out = _run("examples/quickstart.py", "--timesteps", "1500", "--episodes", "2", "--out", str(tmp_path))
    assert "episode 1 (prior)" in out and "| **mean** |" in out
    assert (tmp_path / "adaptation_curve.png").stat().st_size > 1000
    out = _run("examples/adapt_new_task.py", str(tmp_path / "pointgoal_vibmeta.zip"), "--task", "3")
    lines = [line for line in out.splitlines() if line.startswith("episode")]
    assert len(lines) == 3 and "prior" in lines[0] and "posterior of 1 episode" in lines[1]


def test_adapt_new_task_without_a_model_says_what_to_do(tmp_path):
    result = subprocess.run(
        [sys.executable, "examples/adapt_new_task.py", str(tmp_path / "missing.zip")],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert result.returncode != 0 and "quickstart.py" in result.stderr
