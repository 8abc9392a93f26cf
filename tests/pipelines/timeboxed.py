"""Run Python code in a fresh interpreter with a time limit: for the tests whose failure is a hang
(forked workers waiting on threads that did not survive the fork)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


def run_timeboxed(code: str, args: list[str], timeout_s: float, what: str) -> str:
    """``python -c code *args`` from the repository (its packages importable); returns its stdout.
    Fails the test when it runs longer than ``timeout_s`` (the whole process group is killed: forked
    workers too) or exits non-zero (its stderr in the message)."""
    proc = subprocess.Popen([sys.executable, "-c", code, *map(str, args)], cwd=REPO, text=True,
                            env={**os.environ, "PYTHONPATH": str(REPO)}, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, start_new_session=True)
    try:
        out, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        pytest.fail(f"{what} hung (killed after {timeout_s:.0f} s)")
    assert proc.returncode == 0, err
    return out
