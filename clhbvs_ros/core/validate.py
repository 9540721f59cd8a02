"""Checks of configured numbers: a vector, a point in a box, a rotation matrix.

One definition for the nodes' parameters, the scenario files and the gains: a vector's
length, finiteness and bounds; a point inside the workspace box; a rotation.

Each check raises ValueError with one line naming the field and the value
(``K_d = [1.0, 2.0]: expected 7 numbers``); the caller prefixes where the field is
(``parameter``, ``field``, ``gain``).
"""

import array
import math

import numpy as np


def _shown(value):
    """``value`` as a message prints it: a sequence as a list, anything else as given."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (list, tuple, array.array)):
        return list(value)
    return value


def vector(value, name, n=None, lo=-math.inf, hi=math.inf, open_lo=False):
    """Return ``value`` as n finite floats in [lo, hi] ((lo, hi] if open_lo), or raise.

    ``n`` None: any length. A float array; a single number counts as one. The ValueError
    names ``name`` and the value: ``K_d = [...]: expected 7 numbers``, ``K_d = [...]:
    K_d[0] = nan is not finite``, ``K_d = [...]: K_d[0] = 0.0 is outside (0, 1000]``.
    """
    try:
        v = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        v = None
    if v is None or v.ndim > 1 or (n is not None and v.size != n):
        want = f"{n} numbers" if n is not None else "a list of numbers"
        raise ValueError(f"{name} = {_shown(value)!r}: expected {want}")
    v = v.ravel()
    for i, x in enumerate(v):
        if not math.isfinite(x):
            raise ValueError(f"{name} = {v.tolist()}: {name}[{i}] = {x} is not finite")
        if not ((x > lo if open_lo else x >= lo) and x <= hi):
            raise ValueError(f"{name} = {v.tolist()}: {name}[{i}] = {x} is outside "
                             f"{'(' if open_lo else '['}{lo:g}, {hi:g}]")
    return v


def in_box(x, box, name):
    """Raise ValueError unless the 3-vector ``x`` is finite and inside ``box``.

    ``box`` is [x_min, x_max, y_min, y_max, z_min, z_max] (a workspace_box).
    """
    for i in range(3):
        if not (math.isfinite(x[i]) and box[2 * i] <= x[i] <= box[2 * i + 1]):
            raise ValueError(f"{name} = {np.asarray(x).tolist()}: {name}[{i}] = {x[i]} is "
                             f"outside workspace_box [{box[2 * i]:g}, {box[2 * i + 1]:g}]")


def rotation(R, name, tol=1e-4):
    """Return the 3x3 ``R`` re-orthonormalised (SVD), or raise unless it is a rotation.

    A rotation: |R R^T - I| <= ``tol`` elementwise and det R > 0 (printed digits are
    within ``tol`` of one).
    """
    err = float(np.abs(R @ R.T - np.eye(3)).max())
    if err > tol or np.linalg.det(R) <= 0.0:
        raise ValueError(f"{name} = {R.tolist()} is not a rotation matrix "
                         f"(|R R^T - I| = {err:.3g}, det = {np.linalg.det(R):.4g})")
    U, _, Vt = np.linalg.svd(R)
    return U @ Vt
