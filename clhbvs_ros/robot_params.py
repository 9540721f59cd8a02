"""Refuse parameter files that must not drive a real arm (run_robot.sh, before any node).

::

    python -m clhbvs_ros.robot_params PARAMS_DIR [CONFIG_DIR]

Accepted: a folder written by ``python -m clhbvs_ros.configure`` (scripts/configure_fr3.sh)
whose controller_node.yaml names reference pose files taught on the robot: teach_reference
marks each file it writes ``# taught_on: robot`` or ``# taught_on: simulation`` (sim_bridge
was in the graph). A file without the mark (the package's config/fr3/ references, taught
in simulation before the mark existed) is refused too. Relative reference paths resolve
against PARAMS_DIR, then CONFIG_DIR (the installed share/clhbvs_ros/config). Exit 0, or 2
with one line naming the file and what is wrong.
"""

import os
import re
import sys

import yaml

CONFIGURE_MARK = "written by python -m clhbvs_ros.configure"
TAUGHT_ON = re.compile(r"^#\s*taught_on:\s*(\S+)", re.MULTILINE)


class RobotParamsError(ValueError):
    """Why the folder must not drive the robot (one line)."""


def taught_on(path):
    """Return the ``# taught_on:`` mark of a reference pose file (None: no mark)."""
    with open(path, encoding="utf-8") as f:
        m = TAUGHT_ON.search(f.read(4096))
    return m.group(1) if m else None


def check(params_dir, config_dir=None):
    """Raise RobotParamsError unless ``params_dir`` may drive the robot; return the refs."""
    ctl = os.path.join(params_dir, "controller_node.yaml")
    try:
        with open(ctl, encoding="utf-8") as f:
            text = f.read()
    except OSError as exc:
        raise RobotParamsError(f"--params {params_dir}: {exc.strerror}: {ctl}") from None
    if CONFIGURE_MARK not in text.split("\n", 3)[0] + text.split("\n", 3)[1]:
        raise RobotParamsError(f"--params {params_dir}: controller_node.yaml was not written "
                               f"by python -m clhbvs_ros.configure (write the folder with "
                               f"scripts/configure_fr3.sh)")
    doc = yaml.safe_load(text) or {}
    node = next(iter(doc.values()), {}) if doc else {}
    refs = (node.get("ros__parameters") or {}).get("reference_files") or []
    if not refs:
        raise RobotParamsError(f"--params {params_dir}: controller_node.yaml names no "
                               f"reference_files")
    out = []
    for ref in refs:
        candidates = [ref] if os.path.isabs(ref) else \
            [os.path.join(params_dir, ref)] + ([os.path.join(config_dir, ref)]
                                               if config_dir else [])
        path = next((c for c in candidates if os.path.isfile(c)), None)
        if path is None:
            raise RobotParamsError(f"--params {params_dir}: reference file {ref} not found")
        where = taught_on(path)
        if where != "robot":
            raise RobotParamsError(
                f"reference {path} was taught "
                + ("in simulation" if where == "simulation" else
                   "without a taught_on mark (the package's references are taught in "
                   "simulation)")
                + ": teach your references on the robot (scripts/teach_references.sh, "
                "docs/real_robot.md) and write --params with scripts/configure_fr3.sh")
        out.append(path)
    return out


def main(argv=None):
    """CLI: exit 0 or 2 with one line."""
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__)
        sys.exit(0 if argv else 2)
    try:
        check(argv[0], argv[1] if len(argv) > 1 else None)
    except RobotParamsError as exc:
        print(f"run_robot: error: {exc}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    main()
