"""A 4-tag board through ROS: the tag that holds Q hidden for 1 s, then every tag (short run).

Bridge (lockstep, config/scenarios/board.yaml, occlusions Q_TAG:2:1 and all four tags from
3.3 s for 0.4 s) + feature_node
(board_tag_ids) + homography_node + controller_node, parameter files from
``python -m clhbvs_ros.configure``, references taught from rendered frames (as
teach_reference would: the detected corners at each reference, the board pose's normal).
Checked from the topics: 16 points used before and after, 12 (not Q's tag) while it is
hidden, Q's pixel error keeps falling through it; with no point seen the controller holds
with one line and servos on after; every command is within the torque and rate limits.
"""

import os
import subprocess
import sys

import numpy as np

from ros_helpers import Proc
from test_controller_node import _stop_all, _t

LIMITS = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])


def _references(sc, out):
    from sim_bridge.physics import BridgePhysics, CameraRenderer
    from clhbvs_ros.bench.board import board_references
    from clhbvs_ros.vision.reference import ReferencePose
    phys = BridgePhysics(sc)
    cam = CameraRenderer(phys.model, *sc.image_size)
    try:
        refs = board_references(sc, phys, cam)
    finally:
        cam.close()
    for k, (px, n) in refs.items():
        name = f"pose{k}"
        with open(out / f"reference_{name}.yaml", "w") as f:
            f.write(ReferencePose(name, px, n, sc.references[name], 1, 0.0).to_yaml())


def test_board_servos_on_while_q_tag_is_hidden(ros_node, tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import Vector3Stamped
    from std_msgs.msg import Float64MultiArray
    from clhbvs_ros.core.scenario import load_scenario
    from clhbvs_ros.lib.paths import config_path
    scenario = config_path("scenarios", "board.yaml")
    sc = load_scenario(scenario)
    refs, params = tmp_path / "references", tmp_path / "params"
    refs.mkdir()
    _references(sc, refs)
    subprocess.run([sys.executable, "-m", "clhbvs_ros.configure", scenario, "--references",
                    str(refs), "--out", str(params)], check=True, capture_output=True)
    cmds, evs, used = [], [], []
    ros_node.create_subscription(Float64MultiArray, "/effort_controller/commands",
                                 lambda m: cmds.append(np.array(m.data)), 1000)
    ros_node.create_subscription(Vector3Stamped, "/clhbvs/e_v",
                                 lambda m: evs.append((_t(m), m.vector.x, m.vector.y)), 100)
    ros_node.create_subscription(
        DiagnosticArray, "/homography/used_points",
        lambda m: used.append((_t(m), int(dict((v.key, v.value)
                                               for v in m.status[0].values)["count"]))), 100)
    wait = "wait_for_publishers:=['/homography/points', '/features/corners']"
    every_tag = ", ".join(f"'{t}:3.3:0.4'" for t in range(4))     # no point seen
    occlusions = f"occlusions:=['Q_TAG:2:1', {every_tag}]"
    procs = [Proc("sim_bridge", "--params-file", str(params / "sim_bridge.yaml"), "-p", wait,
                  "-p", "lockstep_timeout_s:=10.0", "-p", occlusions,
                  log_path=tmp_path / "bridge.log"),
             Proc("feature_node", "--params-file", str(params / "feature_node.yaml"),
                  log_path=tmp_path / "features.log"),
             Proc("homography_node", "--params-file", str(params / "homography_node.yaml"),
                  log_path=tmp_path / "homography.log"),
             Proc("controller_node", "--params-file", str(params / "controller_node.yaml"),
                  "-p", "vision_delay_s:=0.01", "-p", "vision_wait_timeout_s:=5.0",
                  "-p", "switch_period_s:=1000.0", log_path=tmp_path / "controller.log")]
    try:
        assert ros_node.spin(lambda: bool(evs) and evs[-1][0] >= 4.5, 600.0), \
            "\n".join(p.output()[-1500:] for p in procs)
        log = procs[-1].output()
    finally:
        _stop_all(procs)
    u = np.array(used)
    during = u[(u[:, 0] >= 2.0) & (u[:, 0] < 3.0), 1]
    outside = u[(u[:, 0] < 2.0) | ((u[:, 0] >= 3.05) & (u[:, 0] < 3.3)) | (u[:, 0] >= 3.75), 1]
    none = u[(u[:, 0] > 3.32) & (u[:, 0] < 3.68), 1]
    e = np.array(evs)
    err = np.hypot(e[:, 1], e[:, 2])
    at = {s: float(err[np.searchsorted(e[:, 0], s)]) for s in (1.9, 3.0, 4.45)}
    print(f"\npoints used while Q's tag is hidden: {sorted(set(during.tolist()))}, otherwise "
          f"{sorted(set(outside.tolist()))}; |Q pixel error| at 1.9 / 3.0 / 4.45 s: "
          + " / ".join(f"{v:.2f}" for v in at.values()) + " px")
    assert len(during) >= 25 and set(during.tolist()) == {12}
    assert set(outside.tolist()) == {16} and set(none.tolist()) == {0}
    assert at[1.9] > at[3.0] and at[4.45] < at[1.9]
    tail = log[log.index("measurements fresh: servoing") + 1:]
    holds = [ln for ln in tail.splitlines() if "holding" in ln]
    assert len(holds) == 1 and "measurement is" in holds[0], holds          # one line
    assert tail.count("measurements fresh: servoing") == 1                  # and resumed
    tau = np.array(cmds)
    assert np.all(np.abs(tau) <= LIMITS + 1e-9)
    assert np.all(np.abs(np.diff(tau, axis=0)) <= 1.0 + 1e-9)      # 1000 N m/s at 1 kHz
    assert os.path.getsize(tmp_path / "bridge.log") > 0
