"""Node parameters: declaration with one-line refusals (ConfigError), and --help.

:func:`declare` is how every node declares its table ``{name: (default, description)}``:
ROS ranges, read-only names, unknown names and wrong types in parameter files refused in
one line. :func:`vector_parameter` checks a list parameter (core.validate.vector).
"""

import math
import sys

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

from clhbvs_ros.core import validate


class ConfigError(ValueError):
    """A parameter or file the node cannot start with (one line, exit code 2)."""


def declare(node, parameters, read_only=(), ranges=None):
    """Declare ``{name: (default, description)}`` and return ``{name: value}``.

    Names in ``read_only`` can be set at start (parameter file, -p) but not changed later.
    ``ranges`` maps scalar parameter names to (min, max): a ROS FloatingPointRange /
    IntegerRange in the descriptor (seen by ``ros2 param describe``, enforced by ROS); a
    value outside it is refused at start with one line. ``parameters`` is all the node
    has: a name given for it (``-p``, a parameter file) that it does not declare is refused
    with the closest known name, and so is a value of the wrong type in any of the
    ``--params-file`` files (ROS keeps the first file's value when a later one changes the
    type, without a word).
    """
    from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
    values = {}
    ranges = ranges or {}
    overrides = getattr(node, "_parameter_overrides", {})
    _refuse_unknown(node, overrides, parameters)
    _check_param_files(node, parameters)
    for name, (default, desc) in parameters.items():
        if name in overrides:
            overrides[name] = _float_if_wanted(overrides[name], default)
        descriptor = ParameterDescriptor(description=desc, read_only=name in read_only)
        if name in ranges:
            lo, hi = ranges[name]
            if isinstance(default, int) and not isinstance(default, bool):
                descriptor.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi),
                                                         step=1)]
            else:
                descriptor.floating_point_range = [FloatingPointRange(
                    from_value=float(lo), to_value=float(hi), step=0.0)]
        try:
            node.declare_parameter(name, default, descriptor)
        except InvalidParameterValueException:
            if name not in ranges:
                raise
            value = overrides[name].value if name in overrides else "?"
            raise ConfigError(f"parameter {name} = {value}: must be in "
                              f"[{ranges[name][0]}, {ranges[name][1]}]") from None
        except InvalidParameterTypeException:
            value = overrides[name].value if name in overrides else "?"
            raise ConfigError(f"parameter {name} = {value}: expected a {_kind(default)} "
                              f"(e.g. {default!r})") from None
        values[name] = node.get_parameter(name).value
    defaults = {name: default for name, (default, _) in parameters.items()}
    node.add_pre_set_parameters_callback(
        lambda params: [_float_if_wanted(q, defaults[q.name]) if q.name in defaults else q
                        for q in params])
    return values


def _kind(default):
    """'float', 'list of str', ... : the type a parameter's default asks for."""
    if isinstance(default, list):
        return f"list of {type(default[0]).__name__}" if default else "list"
    return type(default).__name__


def _refuse_unknown(node, overrides, parameters):
    """Refuse a given name the node does not have (ConfigError), naming the closest one."""
    import difflib
    known = set(parameters) | {n for n in overrides if node.has_parameter(n)}
    for name in overrides:
        if name in known or name.startswith("qos_overrides."):
            continue
        close = max(sorted(known), key=lambda k: difflib.SequenceMatcher(None, name, k).ratio())
        raise ConfigError(f"parameter {name} = {overrides[name].value}: {node.get_name()} has "
                          f"no such parameter (closest: {close}; {node.get_name()} --help "
                          f"lists them)")


def _type_fits(value, default):
    """Whether a parameter file's value has the type of ``default`` (ints fit floats)."""
    if isinstance(default, bool) or isinstance(value, bool):
        return isinstance(value, bool) and isinstance(default, bool)
    if isinstance(default, float):
        return isinstance(value, (int, float))
    if isinstance(default, list):
        return isinstance(value, list) and all(
            _type_fits(v, default[0]) for v in value) if default else isinstance(value, list)
    return isinstance(value, type(default))


def _check_param_files(node, parameters):
    """Refuse a value of the wrong type in any ``--params-file`` for this node."""
    import yaml
    argv = _ARGV.get("argv", sys.argv)
    files = [argv[i + 1] for i, a in enumerate(argv[:-1]) if a == "--params-file"]
    keys = {"/**", "**", node.get_name(), "/" + node.get_name(),
            node.get_fully_qualified_name(), "/**/" + node.get_name()}
    for path in files:
        try:
            with open(path, encoding="utf-8") as f:
                data = yaml.safe_load(f)
        except (OSError, yaml.YAMLError):
            continue                        # rcl itself reports what it cannot read
        for key, section in (data or {}).items() if isinstance(data, dict) else ():
            if key not in keys or not isinstance(section, dict):
                continue
            for name, value in _flatten(section.get("ros__parameters") or {}):
                if name in parameters and not _type_fits(value, parameters[name][0]):
                    default = parameters[name][0]
                    raise ConfigError(f"parameter {name} = {value!r} in {path}: expected a "
                                      f"{_kind(default)} (e.g. {default!r})")


def _flatten(tree, prefix=""):
    """(dotted name, value) of a nested ros__parameters mapping."""
    for k, v in tree.items():
        if isinstance(v, dict):
            yield from _flatten(v, f"{prefix}{k}.")
        else:
            yield f"{prefix}{k}", v


_ARGV = {}          # run()'s arguments, for the parameter-file check of declare()


def use_argv(argv):
    """Check the ``--params-file`` files of ``argv`` in declare() (nodes.run.run's argv)."""
    _ARGV["argv"] = list(argv)


def _float_if_wanted(param, default):
    """Return an integer (list) given for a float (list) parameter as floats.

    ``-p stop_at_sim_time_s:=100`` is read by ROS as an integer; a float parameter takes it
    (at start and in set_parameters). Anything else is returned unchanged (and refused by
    the declaration's type check).
    """
    from rclpy.parameter import Parameter
    value = param.value
    if isinstance(default, float) and isinstance(value, int) and not isinstance(value, bool):
        return Parameter(param.name, Parameter.Type.DOUBLE, float(value))
    if isinstance(default, list) and default and isinstance(default[0], float) and \
            param.type_ == Parameter.Type.INTEGER_ARRAY:
        return Parameter(param.name, Parameter.Type.DOUBLE_ARRAY, [float(v) for v in value])
    return param


def vector_parameter(p, name, n, lo=-math.inf, hi=math.inf, open_lo=False):
    """Parameter ``name`` as n finite numbers in [lo, hi] ((lo, hi] if open_lo), or refuse.

    The check is core.validate.vector; its one line becomes a ConfigError
    (``parameter K_d = [...]: K_d[0] = 0.0 is outside (0, 1000]``).
    """
    try:
        return validate.vector(p[name], name, n, lo, hi, open_lo)
    except ValueError as exc:
        raise ConfigError(f"parameter {exc}") from None


def print_help(prog, parameters, extra=""):
    """Print the usage line and the parameter list of a node."""
    print(f"usage: {prog} [--ros-args --params-file FILE -p name:=value ...]{extra}\n"
          f"parameters:")
    for name, (default, desc) in parameters.items():
        print(f"  {name} (default {default!r}): {desc}")
