"""Shared fixtures: the paper scenario and a private ROS domain for ROS tests."""

import os
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

PAPER_SCENARIO = os.path.join(ROOT, "config", "scenarios", "paper.yaml")


@pytest.fixture(scope="session")
def paper():
    """The validated paper scenario."""
    from clhbvs_ros.core.scenario import load_scenario
    return load_scenario(PAPER_SCENARIO)
