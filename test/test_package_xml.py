"""package.xml declares what the package imports, and install path (a) installs the rest.

Every third-party module imported anywhere in clhbvs_ros/ and sim_bridge/ (read with the AST,
imports inside functions included) must be in IMPORTS below, which names its rosdep key. A
module with a key must have that key as a dependency in package.xml; a rosdep pip key and a
module without a key must be installed by docs/install.md's pip line (path a) and listed in
scripts/requirements.txt (path b). A new import with no entry here fails, naming the file.
Entries for modules the code does not import (yet) are not checked.
"""

import ast
import os
import re
import sys
import xml.etree.ElementTree as ET

from conftest import ROOT

PACKAGES = ("clhbvs_ros", "sim_bridge")

#: Import name -> (rosdep key or None, PyPI requirement or None). ROS packages are their own
#: keys (ros/rosdistro jazzy/distribution.yaml); the others are keys of rosdistro's
#: rosdep/base.yaml and rosdep/python.yaml. None: no rosdep key exists; installed with pip.
IMPORTS = {
    "rclpy": ("rclpy", None),
    # the guard's SwitchController client on a ROS install; without it the stand-in services
    "controller_manager_msgs": ("controller_manager_msgs", None),
    "builtin_interfaces": ("builtin_interfaces", None),
    "rcl_interfaces": ("rcl_interfaces", None),
    "rosgraph_msgs": ("rosgraph_msgs", None),
    "std_msgs": ("std_msgs", None),
    "std_srvs": ("std_srvs", None),
    "sensor_msgs": ("sensor_msgs", None),
    "geometry_msgs": ("geometry_msgs", None),
    "diagnostic_msgs": ("diagnostic_msgs", None),
    "visualization_msgs": ("visualization_msgs", None),
    "ament_index_python": ("ament_index_python", None),
    "pinocchio": ("pinocchio", None),                    # ros-jazzy-pinocchio
    "numpy": ("python3-numpy", None),
    "yaml": ("python3-yaml", None),
    "matplotlib": ("python3-matplotlib", None),
    "scipy": ("python3-scipy", None),
    # Ubuntu 24.04's python3-opencv is 4.6; the package needs >= 4.7 (cv2.aruco's
    # generateImageMarker, ArucoDetector): path (a) adds the PyPI wheel in the venv.
    "cv2": ("python3-opencv", "opencv-python-headless"),
    "mujoco": ("python3-mujoco-pip", "mujoco"),
    "rosbags": ("python3-rosbags-pip", "rosbags"),
    "apriltag": (None, "apriltag-python"),
    "dask": (None, "dask"),
    "distributed": (None, "dask"),                       # dask[distributed]
    "optuna": (None, "optuna"),
}

DEPEND_TAGS = ("depend", "exec_depend", "build_export_depend", "run_depend")


def third_party_imports(sources):
    """``{top-level module: [file:line, ...]}`` of non-stdlib, non-package imports."""
    found = {}
    for path, text in sources:
        for node in ast.walk(ast.parse(text, filename=path)):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
                names = [node.module]
            else:
                continue
            for name in names:
                top = name.split(".")[0]
                if top in sys.stdlib_module_names or top in PACKAGES or top == "__future__":
                    continue
                found.setdefault(top, []).append(f"{path}:{node.lineno}")
    return found


def package_sources():
    """(relative path, text) of every Python file of the package's two Python packages."""
    out = []
    for pkg in PACKAGES:
        for folder, _, files in os.walk(os.path.join(ROOT, pkg)):
            for name in sorted(files):
                if name.endswith(".py"):
                    path = os.path.join(folder, name)
                    out.append((os.path.relpath(path, ROOT), open(path, encoding="utf-8").read()))
    return out


def package_xml_keys(text):
    """The run-time dependency keys of a package.xml."""
    root = ET.fromstring(text)
    return {e.text.strip() for tag in DEPEND_TAGS for e in root.iter(tag)}


def pip_names(text):
    """Distribution names on ``pip install`` lines of a shell block (docs/install.md)."""
    names = set()
    for block in re.findall(r"```bash\n(.*?)```", text, flags=re.S):
        joined = re.sub(r"\s#[^\n]*", "", block).replace("\\\n", " ")
        for line in joined.splitlines():
            if "pip install" in line:
                for word in line.split("pip install", 1)[1].split():
                    m = re.match(r"\"?([A-Za-z0-9][A-Za-z0-9._-]*)", word)
                    if m and not word.startswith("-"):
                        names.add(m.group(1).lower())
    return names


def requirement_names(text):
    """Distribution names of a requirements file."""
    return {re.match(r"[A-Za-z0-9._-]+", line).group(0).lower()
            for line in text.splitlines() if line.strip() and not line.startswith("#")}


def dependency_problems(imports, xml_keys, install_pip, requirements, skip_keys):
    """Every import without a declared or installed dependency, one line each."""
    problems = []
    for top, where in sorted(imports.items()):
        if top not in IMPORTS:
            problems.append(f"{where[0]}: import {top} has no entry in test_package_xml.IMPORTS; "
                            "add its rosdep key there and to package.xml (or, with no key, "
                            "its PyPI name to docs/install.md's pip line)")
            continue
        key, pypi = IMPORTS[top]
        if key and key not in xml_keys:
            problems.append(f"{where[0]}: import {top}: package.xml lacks "
                            f"<exec_depend>{key}</exec_depend>")
        if key and key.endswith("-pip") and key not in skip_keys:
            problems.append(f"docs/install.md: rosdep install does not --skip-keys {key} "
                            f"(import {top} is pip-installed into the venv, pinned)")
        if pypi and pypi.lower() not in install_pip:
            problems.append(f"{where[0]}: import {top}: docs/install.md's pip line lacks {pypi}")
        if pypi and pypi.lower() not in requirements:
            problems.append(f"{where[0]}: import {top}: scripts/requirements.txt lacks {pypi}")
    return problems


def _read(*rel):
    return open(os.path.join(ROOT, *rel), encoding="utf-8").read()


def _skip_keys(install_md):
    m = re.search(r"--skip-keys\s+\"([^\"]+)\"", install_md)
    return set(m.group(1).split()) if m else set()


def test_every_import_maps_to_a_declared_dependency():
    imports = third_party_imports(package_sources())
    assert {"rclpy", "numpy", "mujoco", "pinocchio", "cv2"} <= set(imports), imports   # scan sees
    install_md = _read("docs", "install.md")
    problems = dependency_problems(imports, package_xml_keys(_read("package.xml")),
                                   pip_names(install_md), requirement_names(
                                       _read("scripts", "requirements.txt")),
                                   _skip_keys(install_md))
    assert not problems, "\n" + "\n".join(problems)


def test_every_package_xml_key_is_a_known_rosdep_key():
    """A run dependency of package.xml is one of IMPORTS' keys (checked against rosdistro).

    ``rosdep install`` stops at a key it cannot resolve (``python3-optuna`` does not exist:
    optuna has no rosdep key); IMPORTS is where a key is added once checked.
    """
    known = {key for key, _ in IMPORTS.values() if key}
    unknown = sorted(package_xml_keys(_read("package.xml")) - known)
    assert not unknown, (f"package.xml depends on {unknown}, not in test_package_xml.IMPORTS: "
                         "check the key in ros/rosdistro (rosdep/*.yaml, jazzy/distribution.yaml)"
                         " and add the import name and key to IMPORTS")


def test_the_dependency_check_names_an_undeclared_import():
    """Teeth: a new import, a key missing from package.xml and an uninstalled pip module."""
    imports = third_party_imports([("clhbvs_ros/x.py", "import os\nimport numpy as np\n"
                                    "def f():\n    import mujoco\n    from shapely import a\n"
                                    "    import apriltag\n    from . import y\n")])
    assert set(imports) == {"numpy", "mujoco", "shapely", "apriltag"}
    got = dependency_problems(imports, {"python3-numpy"}, {"mujoco"},
                              {"mujoco", "apriltag-python"}, {"python3-mujoco-pip"})
    assert got == [
        "clhbvs_ros/x.py:6: import apriltag: docs/install.md's pip line lacks apriltag-python",
        "clhbvs_ros/x.py:4: import mujoco: package.xml lacks "
        "<exec_depend>python3-mujoco-pip</exec_depend>",
        "clhbvs_ros/x.py:5: import shapely has no entry in test_package_xml.IMPORTS; add its "
        "rosdep key there and to package.xml (or, with no key, its PyPI name to "
        "docs/install.md's pip line)",
    ], got


def test_package_xml_is_valid_and_its_licence_file_exists():
    text = _read("package.xml")
    root = ET.fromstring(text)
    assert root.get("format") == "3"
    lic = root.find("license")
    assert lic.text == "BSD-3-Clause" and os.path.isfile(os.path.join(ROOT, lic.get("file")))
    assert "BSD 3-Clause License" in _read("LICENSE")
    for m in root.iter("maintainer"):
        email = m.get("email")
        assert re.fullmatch(r"[^@\s]+@[^@\s]+\.[a-z]+", email) and \
            not email.endswith(".invalid"), email
    # test_depend only what the suite uses (no ament_copyright: the files carry no headers)
    assert {e.text for e in root.iter("test_depend")} <= {"ament_flake8", "ament_pep257",
                                                          "python3-pytest"}
    from catkin_pkg.package import parse_package_string
    pkg = parse_package_string(text)
    pkg.validate()
    assert pkg.version == "0.1.0"
    setup_py = _read("setup.py")
    assert f'version="{pkg.version}"' in setup_py and pkg.maintainers[0].email in setup_py
