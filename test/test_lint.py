"""Lint as ament_flake8 and ament_pep257 would, and the core's independence from ROS."""

import os
import subprocess
import sys

from conftest import ROOT

PY_DIRS = ["clhbvs_ros", "sim_bridge", "test", "setup.py"]


def test_flake8():
    r = subprocess.run([sys.executable, "-m", "flake8", *PY_DIRS], cwd=ROOT,
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


def test_pep257():
    # ament_pep257's default convention: pep257 without D203, D212, D404.
    r = subprocess.run([sys.executable, "-m", "pydocstyle", "--convention=pep257",
                        "--add-ignore=D203,D212,D404,D105,D107", "clhbvs_ros", "sim_bridge"],
                       cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


def test_core_imports_no_rclpy():
    """Every core module imports with rclpy made unimportable."""
    core = os.path.join(ROOT, "clhbvs_ros", "core")
    mods = [f[:-3] for f in os.listdir(core) if f.endswith(".py") and f != "__init__.py"]
    code = ("import sys; sys.modules['rclpy'] = None\n"
            + "".join(f"import clhbvs_ros.core.{m}\n" for m in mods)
            + "assert 'rclpy' not in [k for k, v in sys.modules.items() if v is not None]\n")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                       env=dict(os.environ, PYTHONPATH=ROOT))
    assert r.returncode == 0, r.stderr
    assert len(mods) >= 7
