"""What a real camera does to an image, applied to rendered ones before detection.

    faults = CameraFaults(noise_sigma=4.0, blur_sigma=1.5)
    images = apply_image_faults(images, faults, rng)     # {camera: RGBA uint8}
    views = miscalibrated_views(views, faults, rng)      # what perception believes of each camera

Pixel faults (in this order): exposure gain and gamma, defocus blur (Gaussian, sigma in
px), motion blur (a line kernel, length in px), shot noise (Poisson, ``photons`` full-well
electrons per 8-bit level 255), Gaussian read noise (sigma in 8-bit levels), JPEG
compression, and an occluder (a grey disc hiding part of one tag of one camera). The
extrinsic fault moves one camera's *believed* pose (chosen at random) by ``calibration_m``
and ``calibration_deg`` in random directions: its images stay the true camera's.
Every draw takes the given `numpy.random.Generator`.
"""

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from .errors import PerceptionError

__all__ = ["CameraFaults", "apply_image_faults", "miscalibrated_views", "occlude_tag"]


@dataclass
class CameraFaults:
    """Faults of the cameras (all off by default); set in the scenario YAML or by `tpgp faults`.

    noise_sigma: Gaussian pixel noise, 8-bit levels.
    photons: shot noise: electrons at level 255 (0: none; 1000 is a small sensor in dim light).
    blur_sigma: defocus blur, Gaussian sigma in pixels.
    motion_blur_px: length of a straight motion-blur kernel in pixels (direction random).
    exposure: gain on the linear intensity (1: as rendered).
    gamma: exponent on the normalised intensity (1: as rendered).
    jpeg_quality: JPEG compression quality 1-100 (0: none).
    occlusion: share (0-1) of one tag's side hidden by a grey disc, in one camera.
    calibration_m, calibration_deg: error of one camera's believed pose (random camera and direction).
    """

    noise_sigma: float = 0.0
    photons: float = 0.0
    blur_sigma: float = 0.0
    motion_blur_px: float = 0.0
    exposure: float = 1.0
    gamma: float = 1.0
    jpeg_quality: int = 0
    occlusion: float = 0.0
    calibration_m: float = 0.0
    calibration_deg: float = 0.0

    def __post_init__(self):
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise PerceptionError(f"camera fault {f.name} = {v!r}; it must be a finite number >= 0")
        if self.exposure <= 0 or self.gamma <= 0:
            raise PerceptionError(f"camera faults exposure = {self.exposure}, gamma = {self.gamma}; both must be > 0")
        if not (self.jpeg_quality == 0 or 1 <= self.jpeg_quality <= 100) or int(self.jpeg_quality) != self.jpeg_quality:
            raise PerceptionError(f"camera fault jpeg_quality = {self.jpeg_quality}; use 0 (none) or an integer 1-100")
        if self.occlusion > 1:
            raise PerceptionError(f"camera fault occlusion = {self.occlusion}; it is a share of the tag, 0-1")

    @property
    def any_fault(self) -> bool:
        return self.any_pixel_fault or self.occlusion > 0 or self.calibration_m > 0 or self.calibration_deg > 0

    @property
    def any_pixel_fault(self) -> bool:
        return (self.noise_sigma > 0 or self.photons > 0 or self.blur_sigma > 0 or self.motion_blur_px > 0
                or self.exposure != 1 or self.gamma != 1 or self.jpeg_quality > 0)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def _rgba(image) -> np.ndarray:
    data = np.asarray(image.data if hasattr(image, "data") else image)
    if data.dtype != np.uint8 or data.ndim != 3 or data.shape[2] not in (3, 4):
        raise PerceptionError(f"camera faults need (h, w, 3 or 4) uint8 images, got {data.dtype} {data.shape}")
    return data


def degrade(image, faults: CameraFaults, rng: np.random.Generator) -> np.ndarray:
    """One image with the pixel faults of ``faults`` (a new (h, w, 4) uint8 array; alpha kept)."""
    import cv2

    data = _rgba(image)
    rgb = data[..., :3].astype(np.float64)
    if faults.exposure != 1 or faults.gamma != 1:
        rgb = 255.0 * np.clip(faults.exposure * rgb / 255.0, 0.0, 1.0) ** faults.gamma
    if faults.blur_sigma > 0:
        rgb = cv2.GaussianBlur(rgb, (0, 0), faults.blur_sigma)
    if faults.motion_blur_px > 0:
        n = max(3, int(math.ceil(faults.motion_blur_px)) | 1)
        kernel = np.zeros((n, n))
        c, a = n // 2, rng.uniform(0.0, math.pi)
        half = faults.motion_blur_px / 2
        cv2.line(kernel, (int(round(c - half * math.cos(a))), int(round(c - half * math.sin(a)))),
                 (int(round(c + half * math.cos(a))), int(round(c + half * math.sin(a)))), 1.0, 1)
        rgb = cv2.filter2D(rgb, -1, kernel / kernel.sum())
    if faults.photons > 0:
        scale = faults.photons / 255.0
        rgb = rng.poisson(np.clip(rgb, 0, 255) * scale) / scale
    if faults.noise_sigma > 0:
        rgb = rgb + rng.normal(0.0, faults.noise_sigma, rgb.shape)
    out = np.empty((*data.shape[:2], 4), np.uint8)
    out[..., :3] = np.clip(np.rint(rgb), 0, 255).astype(np.uint8)
    out[..., 3] = data[..., 3] if data.shape[2] == 4 else 255
    if faults.jpeg_quality > 0:
        ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(out[..., 2::-1]), [cv2.IMWRITE_JPEG_QUALITY,
                                                                                int(faults.jpeg_quality)])
        out[..., :3] = cv2.imdecode(buf, cv2.IMREAD_COLOR)[..., ::-1]
    return out


def occlude_tag(image, corners_px, share: float, rng: np.random.Generator) -> np.ndarray:
    """``image`` with a grey disc over ``share`` of one tag's side, placed at one of its corners."""
    import cv2

    out = np.array(_rgba(image))
    corners = np.asarray(corners_px, float).reshape(4, 2)
    side = float(np.mean(np.linalg.norm(corners - np.roll(corners, 1, axis=0), axis=1)))
    corner = corners[rng.integers(4)]
    cv2.circle(out, (int(round(corner[0])), int(round(corner[1]))), max(1, int(round(share * side))),
               (128, 128, 128, 255), -1)
    return out


def apply_image_faults(images: dict, faults: CameraFaults, rng: np.random.Generator, *, tag_corners=None) -> dict:
    """{camera: image} with the pixel faults applied; with ``faults.occlusion``, one tag seen in
    ``tag_corners`` ({camera: [corners (4, 2)]}) is partly covered in one camera first."""
    out = {name: _rgba(img) for name, img in images.items()}
    if faults.occlusion > 0 and tag_corners:
        seen = [(cam, c) for cam in sorted(tag_corners) for c in tag_corners[cam]]
        if seen:
            cam, corners = seen[rng.integers(len(seen))]
            out[cam] = occlude_tag(out[cam], corners, faults.occlusion, rng)
    if faults.any_pixel_fault:
        out = {name: degrade(img, faults, rng) for name, img in out.items()}
    return out


def miscalibrated_views(views: dict, faults: CameraFaults, rng: np.random.Generator) -> dict:
    """The cameras as a miscalibrated cell believes them: one camera's X_WC moved by ``calibration_m``
    along, and turned ``calibration_deg`` about, a random direction (the same views when both are 0)."""
    from pydrake.math import RigidTransform, RotationMatrix
    from pydrake.common.eigen_geometry import AngleAxis

    if faults.calibration_m == 0 and faults.calibration_deg == 0:
        return dict(views)
    out = dict(views)
    name = sorted(views)[rng.integers(len(views))]
    d, axis = rng.normal(size=3), rng.normal(size=3)
    dX = RigidTransform(RotationMatrix(AngleAxis(math.radians(faults.calibration_deg), axis / np.linalg.norm(axis))),
                        faults.calibration_m * d / np.linalg.norm(d))
    out[name] = dataclasses.replace(views[name], X_WC=views[name].X_WC @ dX)
    return out
