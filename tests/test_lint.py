"""Linting is part of the suite: ruff over every package with the shared configuration."""
import shutil
import subprocess

from conftest import REPO


def test_ruff_clean():
    ruff = shutil.which("ruff")
    assert ruff, "ruff is not installed; run scripts/setup.sh"
    result = subprocess.run([ruff, "check", str(REPO)], capture_output=True, text=True, cwd=REPO)
    assert result.returncode == 0, result.stdout + result.stderr
