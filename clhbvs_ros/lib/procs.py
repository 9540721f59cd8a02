"""Child processes of the benchmark harness: stopped for sure, never left behind; CPU time."""

import os
import signal
import subprocess

_TICK = os.sysconf("SC_CLK_TCK")


def stop_process(proc, timeout_s=10.0):
    """Stop ``proc`` for sure and wait for it.

    SIGINT first (a node shuts down cleanly), then SIGKILL if it is not gone after
    ``timeout_s`` [s] (a loaded machine can make a clean shutdown slow).
    """
    if proc.poll() is not None:
        return
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def cpu_s(pid):
    """Return utime + stime of a process [s] from /proc/<pid>/stat, or None once it is gone."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            fields = f.read().rsplit(b")", 1)[1].split()
    except (OSError, IndexError):
        return None
    return (int(fields[11]) + int(fields[12])) / _TICK      # fields 14, 15 of proc(5)
