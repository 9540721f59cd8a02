"""The benchmark harness never leaves a child process behind (a loaded machine once left a
sim_bridge and a controller_node running after a bench run whose SIGINT shutdown was slow)."""

import subprocess
import sys
import time

from clhbvs_ros.lib.procs import stop_process

_STUBBORN = ("import signal, time; signal.signal(signal.SIGINT, signal.SIG_IGN); "
             "print('ready', flush=True); time.sleep(60)")


def test_a_child_that_ignores_sigint_is_killed():
    p = subprocess.Popen([sys.executable, "-c", _STUBBORN], stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "ready"
    t0 = time.monotonic()
    stop_process(p, timeout_s=0.5)
    assert p.poll() is not None, "the child survived stop_process"
    assert time.monotonic() - t0 < 10


def test_a_child_that_stops_on_sigint_exits_cleanly():
    p = subprocess.Popen([sys.executable, "-c", "import time; print('ready', flush=True); "
                          "time.sleep(60)"], stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "ready"
    stop_process(p, timeout_s=10)
    assert p.returncode not in (None, -9)
