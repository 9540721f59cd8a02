"""Reading YAML files with one-line errors (ROS-free)."""

import yaml


def read_yaml(path, what, error):
    """Return the content of the YAML file ``path``.

    An unreadable file or invalid YAML raises ``error`` (a ValueError subclass) with one
    line naming the file, e.g. "cannot read scenario file 'x.yaml': No such file ...".
    """
    try:
        with open(path, encoding="utf-8") as f:
            return yaml.safe_load(f)
    except OSError as exc:
        raise error(f"cannot read {what} file {path!r}: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        raise error(f"{what} file {path!r} is not valid YAML: "
                    f"{str(exc).splitlines()[0]}") from None
