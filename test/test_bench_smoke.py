"""Smoke run of the core benchmark (figures are printed, not asserted against goals)."""

import os
import subprocess
import sys

from conftest import ROOT


def test_bench_core_quick_prints_every_figure():
    r = subprocess.run([sys.executable, "-m", "clhbvs_ros.bench_core", "--quick"], cwd=ROOT,
                       capture_output=True, text=True, timeout=120,
                       env=dict(os.environ, PYTHONPATH=ROOT))
    assert r.returncode == 0, r.stderr
    for needle in ("control tick", "homography 4 points", "real-time factor"):
        assert needle in r.stdout
