"""``smartpack serve`` and ``review`` on bad input: one line on stderr and an exit, never a hang or a traceback."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SAMPLE = ROOT / "recordings" / "sample"


def smartpack(*args: str, timeout_s: float = 60) -> subprocess.CompletedProcess:
    """The command as a module of this checkout (the venv's ``smartpack`` script may run another one)."""
    return subprocess.run([sys.executable, "-m", "smartpack.cli", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout_s)


def error_line(proc: subprocess.CompletedProcess) -> str:
    assert "Traceback" not in proc.stderr, proc.stderr
    return proc.stderr.strip().splitlines()[-1]


@pytest.mark.parametrize("args", [
    ("review", str(SAMPLE), "--port", "99999"),
    ("review", str(SAMPLE), "--port", "-1"),
    ("serve", "--no-record", "--port", "70000"),
])
def test_a_port_out_of_range_is_refused(args):
    proc = smartpack(*args)
    assert proc.returncode == 2
    assert error_line(proc).endswith(f"argument --port: expected a port number 0-65535, got '{args[-1]}'")
