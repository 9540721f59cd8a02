r"""The nodes' parameter files from one scenario file (simulation and real robot alike).

Usage::

    python -m clhbvs_ros.configure SCENARIO --references DIR --out DIR \\
        [--gains GAINS.yaml] [--set NODE.PARAM=VALUE ...]

Writes ``controller_node.yaml``, ``feature_node.yaml``, ``homography_node.yaml``,
``sim_bridge.yaml`` and ``teach_reference.yaml`` (ROS 2 parameter files, for
``--ros-args --params-file``) into ``--out``. Everything a node needs from the scene comes
from the scenario: the hand-eye mount, the gains and x_hat0, the translation feature, the
tag's family, id and side, the robot model and its joint-name prefix, the schedule; the
reference pose files are the ones taught into ``--references`` (any ``*.yaml`` there that
holds a reference, matched by its ``reference.name`` to the scenario's references). The
other parameters keep the values of the package's ``config/<node>.yaml``. ``--set`` overrides
one parameter (YAML value), e.g. ``--set controller_node.joint_states_topic=/franka/joint_states``.
``--gains`` replaces the controller's gains (and switch ramp) by those of a gains file written
by ``python -m clhbvs_ros.tune`` (a controller_node parameter file of gains only).

The package's own ``config/*.yaml`` are what this writes for ``config/scenarios/paper.yaml``
with the references in ``config/`` (a test checks it). Exit codes: 0, 2 on bad input.
"""

import argparse
import glob
import os
import sys

import yaml

#: node -> the package's parameter file its other parameters come from (None: defaults)
#: the executables configure writes a parameter file for, each named <executable>.yaml
#: (the package's config/<executable>.yaml is its template; teach_reference has none)
NODES = ("controller_node", "feature_node", "homography_node", "sim_bridge", "teach_reference")


class ConfigureError(ValueError):
    """Input the parameter files cannot be made from (one line naming the field)."""


def _template(node):
    """Return the parameters of the package's config/<node>.yaml ({} for teach_reference)."""
    from clhbvs_ros.core.yaml_io import read_yaml
    from clhbvs_ros.lib.paths import config_path
    if node == "teach_reference":
        return {}
    path = config_path(f"{node}.yaml")
    return dict(read_yaml(path, "parameter", ConfigureError)[node]["ros__parameters"])


def find_references(directory, names):
    """Return {name: absolute path} of the reference pose files in ``directory``.

    Raises ConfigureError naming a reference of ``names`` that no file holds.
    """
    from clhbvs_ros.vision.reference import load_reference, ReferenceError
    found = {}
    for path in sorted(glob.glob(os.path.join(directory, "*.yaml"))):
        try:
            ref = load_reference(path)
        except ReferenceError:
            continue                               # not a reference file
        found.setdefault(ref.name, os.path.abspath(path))
    missing = [n for n in names if n not in found]
    if missing:
        raise ConfigureError(f"--references {directory}: no reference file for "
                             f"{', '.join(missing)} (found {sorted(found) or 'none'}; teach "
                             f"them with scripts/teach_references.sh)")
    return {n: found[n] for n in names}


def model_names(model_path):
    """Return (joint-name prefix, base frame) of an MJCF arm: panda_joint1 -> panda_."""
    import mujoco
    model = mujoco.MjModel.from_xml_path(model_path)
    joint1 = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, 0) or ""
    if not joint1.endswith("joint1"):
        raise ConfigureError(f"robot.model {model_path}: first joint {joint1!r} is not "
                             f"named <prefix>joint1")
    base = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, 1) or ""
    return joint1[:-len("joint1")], base


def parameters(scenario, scenario_path, references):
    """Return {node: {param: value}} for a :class:`~clhbvs_ros.core.scenario.Scenario`.

    ``references`` maps the scenario's reference names used by its schedule to files.
    """
    from clhbvs_ros.core.robot_model import default_model_path
    s = scenario
    g = s.gains
    prefix, base = model_names(s.model_path)
    # the package's models by name (portable files; the Panda is the nodes' default)
    model = os.path.abspath(s.model_path)
    if os.path.dirname(model) == os.path.dirname(os.path.abspath(default_model_path())):
        model = os.path.basename(model)[:-len(".xml")]
    model = "" if model == "panda" else model
    files = [references[n] for n in dict.fromkeys(s.sequence)]
    # the file's printed digits (the nodes re-orthonormalise them as the scenario loader does)
    from clhbvs_ros.core.yaml_io import read_yaml
    raw = read_yaml(scenario_path, "scenario", ConfigureError)["scenario"]
    fl = [float(v) for row in raw["camera"]["flange_T_camera"]["R"] for v in row]
    out = {node: _template(node) for node in NODES}
    out["controller_node"].update({
        "joint_prefix": prefix, "robot_model": model,
        "ee_frame": s.ee_frame, "flange_T_camera.R": fl,
        "flange_T_camera.t": [float(v) for v in s.e_t_c],
        "K_d": [float(v) for v in g.K_d], "K_p": [float(v) for v in g.K_p],
        "K_omega": [float(v) for v in g.K_omega], "Gamma": [float(v) for v in g.Gamma],
        "kappa": float(g.kappa), "rho": float(g.rho), "T_e": float(g.T_e),
        "tau_d": float(g.tau_d), "x_hat0": [float(v) for v in s.x_hat0],
        "feature_index": int(s.feature_index), "reference_files": files,
        "reference_sequence": list(s.sequence), "switch_period_s": float(s.switch_period_s),
        "base_frame": base, "tag_side_m": float(s.tag_side_m)})
    out["feature_node"].update({"tag_family": s.tag_family, "tag_id": int(s.tag_id)})
    if s.board is not None:         # a board: every corner with its id (docs/scenarios.md)
        out["feature_node"]["board_tag_ids"] = [int(t) for t in s.board.tag_ids]
        out["teach_reference"]["board_points_m"] = [
            float(v) for v in s.board.points_board().ravel()]
    out["homography_node"].update({"reference_files": files, "reference": s.sequence[0],
                                   # the rotation prior of references without a normal
                                   "joint_prefix": prefix, "robot_model": model,
                                   "ee_frame": s.ee_frame, "flange_T_camera.R": fl})
    out["sim_bridge"].update({"scenario": os.path.abspath(scenario_path),
                              "joint_prefix": prefix, "base_frame": base})
    out["sim_bridge"].pop("camera_rate_hz", None)        # the scenario's camera.rate_hz
    out["teach_reference"].update({"tag_side_m": float(s.tag_side_m), "joint_prefix": prefix})
    return out


#: the controller_node parameters a gains file (python -m clhbvs_ros.tune) may set
GAIN_PARAMETERS = ("K_d", "K_p", "K_omega", "Gamma", "kappa", "rho", "T_e", "tau_d",
                   "switch_ramp_s")


def read_gains(path):
    """Return the controller_node gains of a gains file; ConfigureError names a bad field."""
    from clhbvs_ros.core.yaml_io import read_yaml
    data = read_yaml(path, "gains", ConfigureError)
    try:
        values = data["controller_node"]["ros__parameters"]
    except (TypeError, KeyError):
        raise ConfigureError(f"--gains {path}: expected controller_node: ros__parameters: "
                             f"{{K_p: ..., ...}}, got {data!r}"[:300]) from None
    if not isinstance(values, dict):
        raise ConfigureError(f"--gains {path}: controller_node.ros__parameters must be a "
                             f"mapping, got {values!r}")
    for key, value in values.items():
        if key not in GAIN_PARAMETERS:
            raise ConfigureError(f"--gains {path}: controller_node.{key} is not a gain "
                                 f"(expected {', '.join(GAIN_PARAMETERS)})")
        flat = value if isinstance(value, list) else [value]
        if not flat or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                               for v in flat):
            raise ConfigureError(f"--gains {path}: controller_node.{key} must be numbers, "
                                 f"got {value!r}")
    return dict(values)


def apply_overrides(params, settings):
    """Apply ``NODE.PARAM=VALUE`` strings (VALUE as YAML) to ``params`` in place."""
    for item in settings:
        key, sep, value = item.partition("=")
        node, dot, name = key.partition(".")
        if not sep or not dot or not name:
            raise ConfigureError(f"--set {item!r}: expected NODE.PARAM=VALUE")
        if node not in params:
            raise ConfigureError(f"--set {item!r}: unknown node {node!r} (one of "
                                 f"{', '.join(NODES)})")
        try:
            params[node][name] = yaml.safe_load(value)
        except yaml.YAMLError as exc:
            raise ConfigureError(f"--set {item!r}: value is not YAML: "
                                 f"{str(exc).splitlines()[0]}") from None


def write(params, out_dir, scenario_path):
    """Write one ``<node>.yaml`` per node into ``out_dir``; return the paths."""
    os.makedirs(out_dir, exist_ok=True)
    paths = []
    for node, values in params.items():
        path = os.path.join(out_dir, f"{node}.yaml")
        with open(path, "w", encoding="utf-8") as f:
            f.write(f"# Parameters of {node}, written by python -m clhbvs_ros.configure from\n"
                    f"# {os.path.abspath(scenario_path)}: edit the scenario (or --set), not "
                    f"this file.\n")
            yaml.safe_dump({node: {"ros__parameters": values}}, f, sort_keys=False,
                           default_flow_style=None, width=100)
        paths.append(path)
    return paths


def main(argv=None):
    """CLI; returns the exit code."""
    from clhbvs_ros.core.scenario import load_scenario, ScenarioError
    ap = argparse.ArgumentParser(prog="python -m clhbvs_ros.configure",
                                 description="Write the nodes' parameter files from a "
                                 "scenario file and its taught reference pose files.")
    ap.add_argument("scenario", help="scenario YAML (config/scenarios/*.yaml format)")
    ap.add_argument("--references", required=True,
                    help="directory of the taught reference pose files")
    ap.add_argument("--out", required=True, help="directory to write <node>.yaml into")
    ap.add_argument("--gains", default=None, help="gains file of python -m clhbvs_ros.tune "
                    "(replaces the scenario's gains)")
    ap.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE",
                    help="override one parameter (repeatable)")
    args = ap.parse_args(argv)
    try:
        scenario = load_scenario(args.scenario)
        refs = find_references(args.references, list(dict.fromkeys(scenario.sequence)))
        params = parameters(scenario, args.scenario, refs)
        if args.gains:
            params["controller_node"].update(read_gains(args.gains))
        apply_overrides(params, args.set)
        for path in write(params, args.out, args.scenario):
            print(f"wrote {path}")
    except (ScenarioError, ConfigureError) as exc:
        print(f"configure: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
