"""Where the package's data lives, from a source checkout or an installed tree."""

import os

PACKAGE = "clhbvs_ros"


def share_dir():
    """Return the directory holding config/ (share/clhbvs_ros or the source checkout).

    An installed package (colcon, ``ros2 run``) finds it through AMENT_PREFIX_PATH as
    ``<prefix>/share/clhbvs_ros``; a source checkout uses the repository root.
    """
    # this file is <src_root>/clhbvs_ros/lib/paths.py
    src_root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    if os.path.isdir(os.path.join(src_root, "config")) and \
            os.path.isfile(os.path.join(src_root, "package.xml")):
        return src_root
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        candidate = os.path.join(prefix, "share", PACKAGE)
        if prefix and os.path.isdir(os.path.join(candidate, "config")):
            return candidate
    # An install tree laid out by colcon: <prefix>/lib/python3.X/site-packages/clhbvs_ros
    prefix = os.path.abspath(os.path.join(src_root, "..", "..", ".."))
    candidate = os.path.join(prefix, "share", PACKAGE)
    if os.path.isdir(os.path.join(candidate, "config")):
        return candidate
    raise FileNotFoundError("cannot find the clhbvs_ros share directory (config/); "
                            "source the install's env or set AMENT_PREFIX_PATH")


def config_path(*parts):
    """Return the path of a file under config/, e.g. ``scenarios/paper.yaml``."""
    return os.path.join(share_dir(), "config", *parts)


def resolve_config(path):
    """Return ``path`` if it exists (or is absolute), else the file of that name in config/."""
    if os.path.isabs(path) or os.path.isfile(path):
        return path
    return config_path(path)


def check_writable(path):
    """Raise ValueError (naming the path and the reason) unless a file can be written there.

    Creates the missing parent folders (as writing would); leaves no file behind.
    """
    if os.path.isdir(path):
        raise ValueError(f"{path!r} is a directory (give a file)")
    d = os.path.dirname(os.path.abspath(path))
    try:
        os.makedirs(d, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"cannot create the folder of {path!r} ({exc.strerror})") from None
    existed = os.path.exists(path)
    try:
        with open(path, "a", encoding="utf-8"):
            pass
    except OSError as exc:
        raise ValueError(f"{path!r} is not writable ({exc.strerror})") from None
    if not existed:
        os.remove(path)
