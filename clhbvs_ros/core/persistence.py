"""x_hat and the frozen learning memory in a YAML file (controller_node's persistence_file).

The file also says what they are of (``memory_of``: Q's index, the arm, its camera mount);
a file saved for another one is not loaded.
"""

import os

import numpy as np
import yaml

from . import validate


class PersistenceError(ValueError):
    """A persistence file that cannot be loaded (one line: the reason)."""


def load(path, ctl, box, memory_of):
    """Load x_hat (inside ``box``) and the frozen memory saved for ``memory_of`` into ``ctl``.

    ``ctl`` is a :class:`~clhbvs_ros.core.cl_hbvs.CLHBVSController`; its x_hat and x_hat0
    become the saved x_hat. Raises PersistenceError with the reason.
    """
    try:
        with open(path, encoding="utf-8") as f:
            state = yaml.safe_load(f)
        if not isinstance(state, dict):
            raise ValueError("not a mapping")
        x = np.asarray(state["x_hat"], dtype=float).reshape(3)
        validate.in_box(x, box, "x_hat")
        saved_of = state.get("memory_of", memory_of)
        for k, v in memory_of.items():
            if saved_of.get(k) != v:
                raise ValueError(f"saved for {k} = {saved_of.get(k)!r}, this controller "
                                 f"has {v!r}; not loaded")
        if state.get("memory") is not None:
            ctl.memory.load_state(state["memory"])
        ctl.x_hat = x
        ctl.x_hat0 = x.copy()
    except (OSError, KeyError, TypeError, ValueError, yaml.YAMLError) as exc:
        raise PersistenceError(str(exc)) from None


def save(path, ctl, memory_of):
    """Write ``ctl``'s x_hat, its memory when frozen, and ``memory_of`` to ``path``.

    Written to ``path``.tmp, then renamed over ``path``. Raises OSError.
    """
    mem = ctl.memory
    state = {"x_hat": ctl.x_hat.tolist(),
             "memory": mem.state() if mem.frozen else None, "memory_of": memory_of}
    tmp = path + ".tmp"
    with open(tmp, "w", encoding="utf-8") as f:
        yaml.safe_dump(state, f)
    os.replace(tmp, path)
