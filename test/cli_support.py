"""Helpers of the command tests: the ``vbi`` command in this process, or in a session of its own."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys

from vbi.cli import main


def run_cli(argv, capsys):
    """``vbi ARGV`` in this process: (exit status, stdout, stderr)."""
    try:
        code = main([str(part) for part in argv])
    except SystemExit as exit_:
        code = exit_.code
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def run_vbi(*argv, timeout_s: float = 60.0):
    """``vbi ARGV`` in a session of its own, every process of which is killed should it outlive ``timeout_s``:
    (exit status, stderr)."""
    process = subprocess.Popen([sys.executable, "-m", "vbi.cli", *map(str, argv)], stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        _, stderr = process.communicate(timeout=timeout_s)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, signal.SIGKILL)
    return process.returncode, stderr
