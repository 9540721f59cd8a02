"""The simulated plant: what separates the paper's idealised arm from a real one (ROS-free).

One definition shared by the offline simulator (:mod:`clhbvs_ros.core.offline_sim`) and
the sim bridge (:mod:`sim_bridge.physics`). A :class:`Plant` holds

* ``rotor_inertia`` (7,) [kg m^2]: reflected rotor inertia added to each joint (MuJoCo
  ``dof_armature``). A real Panda/FR3 has about 0.1 per joint (the value of MuJoCo
  Menagerie's Panda); the paper's simulation has none.
* ``friction``: Gaz et al. 2019 identified joint friction (:class:`GazFriction`), applied
  as a joint torque ``-tau_f(dq)`` at every physics step; ``None``: frictionless.
* ``joint_position_noise_std`` [rad], ``joint_velocity_noise_std`` [rad/s] and
  ``encoder_resolution`` [rad]: the measured joint state is ``q`` plus Gaussian noise,
  quantised to the encoder's step, and ``dq`` plus Gaussian noise.
* ``camera_latency_s`` and ``camera_latency_jitter_s`` [s]: each frame reaches the
  pipeline ``latency + U(-jitter, +jitter)`` after its capture (stamped with the capture
  time, like a RealSense frame's header).
* ``exposure_s`` [s]: motion blur. A frame integrates the scene over the exposure that ends
  at the capture stamp; the offline simulator averages the projected corners over it, the
  bridge averages renders over it. 0: no blur.

Two named plants are built in: ``ideal`` (the paper's plant: all of the above zero or
off) and ``realistic`` (values below). A scenario file may define or override them in its
``plant:`` section (see config/scenarios/paper.yaml and docs/scenarios.md).
"""

from dataclasses import dataclass, field, replace
import math

import numpy as np

#: Gaz, Cognetti, Oliva, Robuffo Giordano, De Luca, "Dynamic Identification of the Franka
#: Emika Panda Robot With Retrieval of Feasible Parameters Using Penalty-Based
#: Optimization", IEEE RA-L 4(4):4147-4154, 2019, supplementary table of the identified
#: friction (reference [40] of the seed paper).
GAZ2019_PHI1 = (0.54615, 0.87224, 0.64068, 1.2794, 0.83904, 0.30301, 0.56489)
GAZ2019_PHI2 = (5.1181, 9.0657, 10.136, 5.5903, 8.3469, 17.133, 10.336)
GAZ2019_PHI3 = (0.039533, 0.025882, -0.04607, 0.036194, 0.026226, -0.021047, 0.0035526)

#: Reflected rotor inertia per joint of MuJoCo Menagerie's Panda [kg m^2].
MENAGERIE_ARMATURE = 0.1
#: Encoder step [rad] assumed for ``realistic``: a 19-bit absolute encoder per turn
#: (2 pi / 2^19). Franka publishes no figure; this is the order of a joint encoder.
ENCODER_19BIT = 2.0 * math.pi / 2 ** 19


class PlantError(ValueError):
    """Invalid plant definition; the message names the field and the value."""


@dataclass(frozen=True)
class GazFriction:
    """Gaz 2019 joint friction per joint [N m].

    ``tau_f(dq) = phi1/(1+exp(-phi2 (dq+phi3))) - phi1/(1+exp(-phi2 phi3))``;
    ``tau_f(0) = 0`` and tau_f increases with dq. ``tau_f`` is the torque the motors
    spend on friction; the plant feels ``-tau_f``.
    """

    phi1: np.ndarray = field(default_factory=lambda: np.array(GAZ2019_PHI1))
    phi2: np.ndarray = field(default_factory=lambda: np.array(GAZ2019_PHI2))
    phi3: np.ndarray = field(default_factory=lambda: np.array(GAZ2019_PHI3))

    def __post_init__(self):
        """Convert to arrays and check shapes."""
        for name in ("phi1", "phi2", "phi3"):
            v = np.asarray(getattr(self, name), dtype=float).ravel()
            if v.size != 7 or not np.all(np.isfinite(v)):
                raise PlantError(f"field 'friction.{name}' must be 7 finite numbers, "
                                 f"got {v.tolist()}")
            object.__setattr__(self, name, v)
        # the constant offset phi1 / (1 + exp(-phi2 phi3)), once
        object.__setattr__(self, "_offset",
                           self.phi1 / (1.0 + np.exp(-self.phi2 * self.phi3)))

    def torque(self, dq):
        """tau_f(dq) [N m] (the motors' friction torque; the plant feels -tau_f)."""
        return self.phi1 / (1.0 + np.exp(-self.phi2 * (np.asarray(dq) + self.phi3))) \
            - self._offset


@dataclass(frozen=True)
class Plant:
    """A plant definition (see the module docstring for each field)."""

    name: str = "ideal"
    rotor_inertia: np.ndarray = field(default_factory=lambda: np.zeros(7))
    friction: GazFriction = None
    joint_position_noise_std: float = 0.0
    joint_velocity_noise_std: float = 0.0
    encoder_resolution: float = 0.0
    camera_latency_s: float = 0.0
    camera_latency_jitter_s: float = 0.0
    exposure_s: float = 0.0

    def __post_init__(self):
        """Check every field (one-line errors naming the field)."""
        arm = np.asarray(self.rotor_inertia, dtype=float).ravel()
        if arm.size != 7 or not np.all(np.isfinite(arm)) or np.any(arm < 0):
            raise PlantError(f"field 'plant.{self.name}.rotor_inertia' must be 7 numbers "
                             f">= 0, got {arm.tolist()}")
        object.__setattr__(self, "rotor_inertia", arm)
        for name in ("joint_position_noise_std", "joint_velocity_noise_std",
                     "encoder_resolution", "camera_latency_s", "camera_latency_jitter_s",
                     "exposure_s"):
            v = getattr(self, name)
            try:
                v = float(v)
            except (TypeError, ValueError):
                raise PlantError(f"field 'plant.{self.name}.{name}' must be a number, "
                                 f"got {v!r}") from None
            if not (math.isfinite(v) and v >= 0.0):
                raise PlantError(f"field 'plant.{self.name}.{name}' must be >= 0, "
                                 f"got {v!r}")
            object.__setattr__(self, name, v)
        if self.camera_latency_jitter_s > self.camera_latency_s:
            raise PlantError(f"field 'plant.{self.name}.camera_latency_jitter_s' = "
                             f"{self.camera_latency_jitter_s} exceeds camera_latency_s = "
                             f"{self.camera_latency_s} (a frame cannot arrive before its "
                             f"capture)")

    @property
    def is_ideal(self):
        """True when nothing differs from the paper's plant."""
        return (not np.any(self.rotor_inertia) and self.friction is None
                and self.joint_position_noise_std == 0 and self.joint_velocity_noise_std == 0
                and self.encoder_resolution == 0 and self.camera_latency_s == 0
                and self.exposure_s == 0)

    def compensations(self):
        """Return the controller settings this plant calls for (one definition for all).

        Latency compensation where frames arrive late (the paper's law loses the tag from
        about 66 ms of camera latency, docs/design.md), friction compensation where the
        plant has friction. The offline simulator's defaults (``simulate``) and the ROS
        demo's controller (``demo_sim.sh --plant``) take them from here.
        """
        return {"latency_compensation": self.camera_latency_s > 0,
                "friction_compensation": self.friction is not None}

    # -- physics ---------------------------------------------------------------------
    def apply_to_model(self, mj_model):
        """Set the rotor inertia of the first 7 dofs of a MuJoCo model."""
        mj_model.dof_armature[:7] = self.rotor_inertia

    def friction_torque(self, dq):
        """Joint torque the plant feels from friction, ``-tau_f(dq)`` [N m] (zeros if none)."""
        if self.friction is None:
            return np.zeros(7)
        return -self.friction.torque(dq)

    # -- sensors ---------------------------------------------------------------------
    def measure_joints(self, q, dq, rng):
        """(q, dq) as the robot reports them: noise, then the encoder's quantisation."""
        q = np.asarray(q, dtype=float)
        dq = np.asarray(dq, dtype=float)
        if self.joint_position_noise_std > 0:
            q = q + rng.normal(0.0, self.joint_position_noise_std, q.shape)
        if self.encoder_resolution > 0:
            q = np.round(q / self.encoder_resolution) * self.encoder_resolution
        if self.joint_velocity_noise_std > 0:
            dq = dq + rng.normal(0.0, self.joint_velocity_noise_std, dq.shape)
        return q, dq

    def frame_latency(self, rng, mean=None):
        """Return the capture-to-delivery time of one frame [s].

        ``mean`` (default: the plant's camera_latency_s) + U(-jitter, jitter), >= 0.
        """
        mean = self.camera_latency_s if mean is None else float(mean)
        if self.camera_latency_jitter_s > 0:
            return max(0.0, mean + rng.uniform(-self.camera_latency_jitter_s,
                                               self.camera_latency_jitter_s))
        return mean


IDEAL = Plant("ideal")
REALISTIC = Plant("realistic", rotor_inertia=np.full(7, MENAGERIE_ARMATURE),
                  friction=GazFriction(), joint_position_noise_std=0.0,
                  joint_velocity_noise_std=1e-3, encoder_resolution=ENCODER_19BIT,
                  camera_latency_s=0.060, camera_latency_jitter_s=0.010, exposure_s=0.0)
#: The built-in plants by name.
BUILTIN = {"ideal": IDEAL, "realistic": REALISTIC}

_FIELDS = ("rotor_inertia", "friction", "joint_position_noise_std",
           "joint_velocity_noise_std", "encoder_resolution", "camera_latency_s",
           "camera_latency_jitter_s", "exposure_s")


def parse_plant(name, raw, base=None):
    """Build a :class:`Plant` named ``name`` from a dict (a ``plant:`` entry of a scenario).

    Fields not given keep the value of ``base`` (default: the built-in plant of that name,
    else ``ideal``). ``friction`` is ``gaz2019``, ``none`` or ``{phi1, phi2, phi3}``.
    """
    if base is None:
        base = BUILTIN.get(name, IDEAL)
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise PlantError(f"field 'plant.{name}' must be a mapping of plant fields, got {raw!r}")
    unknown = sorted(set(raw) - set(_FIELDS))
    if unknown:
        raise PlantError(f"field 'plant.{name}.{unknown[0]}' is not a plant field "
                         f"(expected one of {', '.join(_FIELDS)})")
    kw = {}
    for key, value in raw.items():
        if key == "friction":
            kw[key] = _parse_friction(name, value)
        elif key == "rotor_inertia":
            try:
                v = np.asarray(value, dtype=float).ravel()
            except (TypeError, ValueError):
                raise PlantError(f"field 'plant.{name}.rotor_inertia' must be numbers, "
                                 f"got {value!r}") from None
            kw[key] = np.full(7, v[0]) if v.size == 1 else v
        else:
            kw[key] = value
    return replace(base, name=name, **kw)


def _parse_friction(name, value):
    if value is None or value == "none" or value is False:
        return None
    if value == "gaz2019":
        return GazFriction()
    if isinstance(value, dict) and set(value) == {"phi1", "phi2", "phi3"}:
        try:
            return GazFriction(value["phi1"], value["phi2"], value["phi3"])
        except (TypeError, ValueError) as exc:
            raise PlantError(str(exc).replace("field '", f"field 'plant.{name}.", 1)) from None
    raise PlantError(f"field 'plant.{name}.friction' must be gaz2019, none or "
                     f"{{phi1, phi2, phi3}}, got {value!r}")


def parse_plants(raw):
    """All plants of a scenario's ``plant:`` section (built-ins included), by name."""
    plants = dict(BUILTIN)
    if raw is None:
        return plants
    if not isinstance(raw, dict):
        raise PlantError(f"field 'plant' must map plant names to their fields, got {raw!r}")
    for name, fields in raw.items():
        plants[str(name)] = parse_plant(str(name), fields)
    return plants
