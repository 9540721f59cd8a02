"""ament_python package clhbvs_ros (colcon build, then ros2 run clhbvs_ros <node>)."""

import glob
import os

from setuptools import find_packages, setup

package_name = "clhbvs_ros"


def tree(src, dst_root, strip=""):
    """data_files entries installing every file under src into dst_root (minus strip)."""
    entries = {}
    for path in glob.glob(os.path.join(src, "**", "*"), recursive=True):
        if os.path.isfile(path) and "__pycache__" not in path:
            rel = os.path.relpath(os.path.dirname(path), strip) if strip else os.path.dirname(path)
            entries.setdefault(os.path.join(dst_root, rel), []).append(path)
    return sorted(entries.items())


share = os.path.join("share", package_name)

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    package_data={package_name: ["models/*.xml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        (share, ["package.xml", "LICENSE"]),
    ] + tree("config", share) + tree(os.path.join(package_name, "models"), share, package_name),
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="clhbvs_ros maintainers",
    maintainer_email="maintainers@users.noreply.clhbvsros.example",
    description="CL-HBVS visual servoing (Lai et al., IEEE TIE 2023) for Franka Panda/FR3",
    license="BSD-3-Clause",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "simulate = clhbvs_ros.simulate:main_cli",
            "configure = clhbvs_ros.configure:main",
            "sweep = clhbvs_ros.sweep:main_cli",
            "tune = clhbvs_ros.tune:main_cli",
            "sim_bridge = sim_bridge.node:main",
            "feature_node = clhbvs_ros.nodes.feature_node:main",
            "homography_node = clhbvs_ros.nodes.homography_node:main",
            "teach_reference = clhbvs_ros.nodes.teach_reference:main",
            "controller_node = clhbvs_ros.nodes.controller_node:main",
            "recorder = clhbvs_ros.nodes.recorder:main",
            "guard = clhbvs_ros.nodes.guard_node:main",
            "bag_recover = clhbvs_ros.bag_recover:main_cli",
            "calibrate_hand_eye = clhbvs_ros.calibrate_hand_eye:main_cli",
        ],
    },
)
