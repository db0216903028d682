"""Type-check the algorithm layer (the lint itself: test_flake8.py and test_pep257.py)."""

from __future__ import annotations

from pathlib import Path
import subprocess
import sys

ROOT = Path(__file__).resolve().parent.parent


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, '-m', *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)


def test_mypy_on_the_algorithm_layer():
    result = run('mypy', '--no-error-summary', 'wheelchair_control/core')
    assert result.returncode == 0, result.stdout[-4000:]
