"""The simulated camera: lens distortion, sensor noise and motion blur (ROS-free).

One definition shared by the sim bridge (which renders images: :meth:`CameraModel.apply_image`)
and the offline simulator (which projects points: :meth:`CameraModel.measure_corners`, the
pixel-displacement model of the same effects). A :class:`CameraModel` holds

* ``distortion`` (k1, k2, p1, p2, k3): Brown-Conrady radial and tangential distortion, the
  OpenCV ``plumb_bob`` model the bridge publishes in CameraInfo D. A point at ideal pinhole
  pixel p of K appears at ``distort(K, D, p)``; the feature pipeline undistorts the
  detected corners with D back into the ideal image of K.
* ``noise_sigma`` [grey levels of 8 bits]: Gaussian sensor noise added to every pixel of
  the bridge's image. The offline simulator adds its corner-equivalent
  (:attr:`CameraModel.corner_noise_px`: ``noise_sigma * CORNER_PX_PER_GREY``) to the
  distorted corners.
* ``exposure_s`` [s]: motion blur. A frame integrates the scene over the exposure that ends
  at its capture stamp (the bridge averages renders over it, the offline simulator the
  projected corners: the blurred edges' centroid); the plant's ``exposure_s`` is the same
  effect, the longer of the two applies (:func:`blur_exposure_s`).

Two named cameras are built in: ``ideal`` (the paper's pinhole camera: no distortion, noise
or blur) and ``realistic`` (values below). A scenario's ``camera.model`` selects one (default
``ideal``), ``camera.models`` may define or override them (docs/scenarios.md).
"""

from dataclasses import dataclass, field, replace
import math

import numpy as np

#: Corner standard deviation [px] per grey level of sensor noise, for the paper's 11.7 cm
#: tag at 0.3-0.5 m rendered 640x480 and detected by apriltag (corners of the rendered,
#: noisy image vs the true projections): measured by ``python -m clhbvs_ros.bench.camera
#: --noise-gain``.
CORNER_PX_PER_GREY = 0.0019

#: The built-in ``realistic`` camera: a moderate wide-angle lens (about 14 px of radial
#: distortion at the image corners of the paper's 612 px camera), 2 grey levels of noise
#: (an 8-bit colour sensor in office light), a 10 ms exposure.
REALISTIC_DISTORTION = (-0.12, 0.08, 0.0005, -0.0003, -0.02)


class CameraModelError(ValueError):
    """Invalid camera definition; the message names the field and the value."""


def _normalised(K, p):
    """Pixels (N, 2) -> normalised image coordinates (N, 2) of K (skew allowed)."""
    p = np.asarray(p, dtype=float).reshape(-1, 2)
    y = (p[:, 1] - K[1, 2]) / K[1, 1]
    x = (p[:, 0] - K[0, 2] - K[0, 1] * y) / K[0, 0]
    return np.column_stack([x, y])


def _pixels(K, n):
    """Normalised image coordinates (N, 2) -> pixels (N, 2) of K."""
    return np.column_stack([K[0, 0] * n[:, 0] + K[0, 1] * n[:, 1] + K[0, 2],
                            K[1, 1] * n[:, 1] + K[1, 2]])


def _distort_normalised(D, n):
    k1, k2, p1, p2, k3 = D
    x, y = n[:, 0], n[:, 1]
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return np.column_stack([xd, yd])


def _jacobian_normalised(D, n):
    """d(distorted)/d(ideal) (N, 2, 2) in normalised coordinates."""
    k1, k2, p1, p2, k3 = D
    x, y = n[:, 0], n[:, 1]
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    d_radial = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)      # d radial / d r2
    J = np.empty((n.shape[0], 2, 2))
    J[:, 0, 0] = radial + 2 * x * x * d_radial + 2 * p1 * y + 6 * p2 * x
    J[:, 0, 1] = 2 * x * y * d_radial + 2 * p1 * x + 2 * p2 * y
    J[:, 1, 0] = 2 * x * y * d_radial + 2 * p1 * x + 2 * p2 * y
    J[:, 1, 1] = radial + 2 * y * y * d_radial + 6 * p1 * y + 2 * p2 * x
    return J


def distort(K, D, p):
    """Ideal pinhole pixels ``p`` (N, 2) of K -> where the lens ``D`` images them [px]."""
    D = np.asarray(D, dtype=float)
    return _pixels(K, _distort_normalised(D, _normalised(K, p)))


def undistort(K, D, p, iterations=20, tol=1e-12):
    """Distorted pixels ``p`` (N, 2) -> ideal pinhole pixels of K (inverse of :func:`distort`).

    Newton's method on the distortion in normalised coordinates, from the pixel itself;
    converges to machine precision within a few steps for a lens that is invertible over
    the image (OpenCV's fixed-point ``undistortPoints`` stops at about 1e-5 px).
    """
    D = np.asarray(D, dtype=float)
    target = _normalised(K, p)
    n = target.copy()
    with np.errstate(all="ignore"):     # a lens that does not invert: NaN, not a warning
        for _ in range(iterations):
            r = _distort_normalised(D, n) - target
            if not float(np.abs(r).max(initial=0.0)) >= tol:    # converged (or NaN)
                break
            J = _jacobian_normalised(D, n)              # 2x2 inverse in closed form
            det = J[:, 0, 0] * J[:, 1, 1] - J[:, 0, 1] * J[:, 1, 0]
            n = n - np.column_stack([J[:, 1, 1] * r[:, 0] - J[:, 0, 1] * r[:, 1],
                                     J[:, 0, 0] * r[:, 1] - J[:, 1, 0] * r[:, 0]]) / det[:, None]
        if not float(np.abs(_distort_normalised(D, n) - target).max(initial=0.0)) < 1e-9:
            return np.full_like(target, np.nan)
    return _pixels(K, n)


def distortion_maps(K, D, size):
    """Remap tables (map_x, map_y) float32 (H, W) for ``cv2.remap`` of an ideal render.

    Pixel (u, v) of the distorted image takes the ideal image at ``undistort(K, D, (u, v))``.
    """
    W, H = int(size[0]), int(size[1])
    u, v = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
    src = undistort(K, D, np.column_stack([u.ravel(), v.ravel()]))
    return (src[:, 0].reshape(H, W).astype(np.float32),
            src[:, 1].reshape(H, W).astype(np.float32))


@dataclass(frozen=True)
class CameraModel:
    """A simulated camera (see the module's docstring); all zero: the ideal pinhole."""

    name: str = "ideal"
    distortion: np.ndarray = field(default_factory=lambda: np.zeros(5))
    noise_sigma: float = 0.0
    exposure_s: float = 0.0

    def __post_init__(self):
        """Check every field (one-line errors naming the field)."""
        D = np.asarray(self.distortion, dtype=float).ravel() \
            if np.size(self.distortion) else np.zeros(0)
        if D.size != 5 or not np.all(np.isfinite(D)):
            raise CameraModelError(f"field 'camera.models.{self.name}.distortion' must be 5 "
                                   f"finite numbers k1 k2 p1 p2 k3, got {np.ravel(D).tolist()}")
        object.__setattr__(self, "distortion", D)
        for name in ("noise_sigma", "exposure_s"):
            v = getattr(self, name)
            try:
                v = float(v)
            except (TypeError, ValueError):
                raise CameraModelError(f"field 'camera.models.{self.name}.{name}' must be a "
                                       f"number, got {v!r}") from None
            if not (math.isfinite(v) and v >= 0.0):
                raise CameraModelError(f"field 'camera.models.{self.name}.{name}' must be "
                                       f">= 0, got {v!r}")
            object.__setattr__(self, name, v)

    @property
    def distorted(self):
        """True when the lens distorts."""
        return bool(np.any(self.distortion))

    @property
    def is_ideal(self):
        """True when nothing differs from the paper's pinhole camera."""
        return not self.distorted and self.noise_sigma == 0 and self.exposure_s == 0

    @property
    def corner_noise_px(self):
        """Corner noise [px] of the sensor noise (the offline simulator's equivalent)."""
        return self.noise_sigma * CORNER_PX_PER_GREY

    def check_lens(self, K, size):
        """Raise CameraModelError unless the lens is invertible over the whole image."""
        if not self.distorted:
            return
        W, H = size
        edge = np.array([(u, v) for u in np.linspace(0, W - 1, 33)
                         for v in np.linspace(0, H - 1, 25)])
        back = distort(K, self.distortion, undistort(K, self.distortion, edge))
        err = float(np.nan_to_num(np.abs(back - edge), nan=np.inf).max())
        if err > 1e-6:
            raise CameraModelError(f"field 'camera.models.{self.name}.distortion' = "
                                   f"{self.distortion.tolist()} does not invert over the "
                                   f"{W}x{H} image ({err:.3g} px off)")

    # -- the bridge: images ----------------------------------------------------------
    def image_pipeline(self, K, size, seed=0):
        """Return ``f(img) -> img`` that distorts and adds noise to an ideal render (uint8)."""
        import cv2
        maps = distortion_maps(K, self.distortion, size) if self.distorted else None
        rng = np.random.default_rng([seed, 2331])
        sigma = self.noise_sigma

        def apply(img):
            if maps is not None:
                img = cv2.remap(img, maps[0], maps[1], cv2.INTER_LINEAR,
                                borderMode=cv2.BORDER_REPLICATE)
            if sigma > 0:
                noisy = img.astype(np.float32)
                noisy += rng.standard_normal(img.shape, dtype=np.float32) * np.float32(sigma)
                img = np.clip(noisy, 0, 255).round().astype(np.uint8)
            return img
        return apply

    # -- the offline simulator: points -----------------------------------------------
    def measure_corners(self, K, p_ideal, rng):
        """Corners the feature pipeline reports for ideal pinhole corners ``p_ideal`` [px].

        The lens moves them (:func:`distort`), the detection adds the sensor noise's
        corner-equivalent in the distorted image, the pipeline undistorts with D.
        """
        p = np.asarray(p_ideal, dtype=float)
        if not self.distorted and self.noise_sigma == 0:
            return p
        p_d = distort(K, self.distortion, p) if self.distorted else p
        if self.noise_sigma > 0:
            p_d = p_d + rng.normal(0.0, self.corner_noise_px, p_d.shape)
        return undistort(K, self.distortion, p_d) if self.distorted else p_d


IDEAL_CAMERA = CameraModel()
REALISTIC_CAMERA = CameraModel(name="realistic", distortion=np.array(REALISTIC_DISTORTION),
                               noise_sigma=2.0, exposure_s=0.010)
_FIELDS = ("distortion", "noise_sigma", "exposure_s")


def parse_cameras(section):
    """Return name -> CameraModel: the built-ins overridden/extended by ``camera.models``."""
    cameras = {"ideal": IDEAL_CAMERA, "realistic": REALISTIC_CAMERA}
    if section is None:
        return cameras
    if not isinstance(section, dict):
        raise CameraModelError(f"field 'camera.models' must map names to camera "
                               f"definitions, got {section!r}")
    for name, spec in section.items():
        name = str(name)
        spec = {} if spec is None else spec
        if not isinstance(spec, dict):
            raise CameraModelError(f"field 'camera.models.{name}' must be a mapping, "
                                   f"got {spec!r}")
        unknown = sorted(set(spec) - set(_FIELDS))
        if unknown:
            raise CameraModelError(f"field 'camera.models.{name}.{unknown[0]}' is not a "
                                   f"camera field (known: {', '.join(_FIELDS)})")
        base = cameras.get(name, IDEAL_CAMERA)
        cameras[name] = replace(base, name=name, **spec)
    return cameras


def blur_exposure_s(plant, camera):
    """Return the exposure a frame integrates over [s]: the plant's or the camera's, longer."""
    return max(float(getattr(plant, "exposure_s", 0.0)), camera.exposure_s)
