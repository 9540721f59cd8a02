"""The colcon install tree that `ros2 run` relies on (built by scripts/setup_env.sh)."""

import os
import signal
import subprocess

import pytest

from conftest import ROOT

INSTALL = os.path.join(ROOT, "install", "clhbvs_ros")
LIB = os.path.join(INSTALL, "lib", "clhbvs_ros")
SHARE = os.path.join(INSTALL, "share", "clhbvs_ros")
# Every executable the package installs; names are kept once chosen (setup.py).
EXECUTABLES = ["bag_recover", "calibrate_hand_eye", "configure", "controller_node", "feature_node",
               "guard", "homography_node", "recorder", "sim_bridge", "simulate", "sweep",
               "teach_reference", "tune"]


def test_ament_marker_and_share_files():
    marker = os.path.join(INSTALL, "share", "ament_index", "resource_index", "packages",
                          "clhbvs_ros")
    assert os.path.isfile(marker)
    assert os.path.isfile(os.path.join(SHARE, "package.xml"))
    for rel in ("config/scenarios/paper.yaml", "config/fastdds_shm.xml", "models/panda.xml"):
        assert os.path.isfile(os.path.join(SHARE, rel)), rel


def test_ament_index_resolves_the_package():
    env = dict(os.environ, AMENT_PREFIX_PATH=INSTALL)
    code = ("from ament_index_python.packages import get_package_prefix, "
            "get_package_share_directory as s; print(get_package_prefix('clhbvs_ros')); "
            "print(s('clhbvs_ros'))")
    out = subprocess.run([os.path.join(ROOT, ".venv", "bin", "python"), "-c", code], env=env,
                         capture_output=True, text=True, timeout=60, cwd="/")
    assert out.returncode == 0, out.stderr
    prefix, share = out.stdout.split()
    assert os.path.realpath(prefix) == os.path.realpath(INSTALL)
    assert os.path.realpath(share) == os.path.realpath(SHARE)


def test_installed_console_scripts_are_exactly_the_declared_ones():
    assert sorted(os.listdir(LIB)) == sorted(EXECUTABLES)


@pytest.mark.parametrize("name", EXECUTABLES)
def test_console_script_starts_and_exits_cleanly(name, tmp_path):
    """Runs from the install tree (cwd elsewhere, installed package only)."""
    exe = os.path.join(LIB, name)
    assert os.access(exe, os.X_OK)
    # what sourcing install/setup.bash gives: the installed package only, no source tree
    site = os.path.join(INSTALL, "lib", "python3.12", "site-packages")
    env = dict(os.environ, AMENT_PREFIX_PATH=INSTALL, PYTHONPATH=site)
    proc = subprocess.Popen([exe, "--help"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            env=env, cwd=str(tmp_path), text=True)
    try:     # --help exits once the imports are done: seconds, more on a loaded machine
        out, err = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=5)
    assert proc.returncode == 0, err
    assert "usage" in out.lower()
