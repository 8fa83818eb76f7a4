"""Synthetic calibration sets of a known camera per family, for z-scores of the reported σ.

Each family has a camera of a realistic kind (1280 x 960 px, distortion of the
size such lenses have), 14 seeded board poses like a real calibration (the board
over the centre, corners and edges of the frame, tilted up to 45°, every corner
inside the frame) and Gaussian corner noise, projected with the family's own
OpenCV projection (:func:`camval.calibrate.opencv.project_points`). A fit's
z-scores are ``(recovered - true) / σ`` of its intrinsics; with a right σ they
are N(0, 1) over seeds. Used by ``benchmarks/calibration_zscores.py`` and
``tests/calibrate/test_zscores.py``.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from camval.calibrate.opencv import CalibrationResult, calibrate_opencv, project_points
from camval.calibrate.uncertainty import intrinsic_names_for
from camval.detect.checkerboard import Detection
from camval.targets.definitions import load_target
from camval.targets.poses import generate_poses

BOARD = load_target("checkerboard_9x6_20mm")
SIZE = (1280, 960)
SENSOR_MM = (25.6, 19.2)  # 20 µm pixels
VIEWS = 14
NOISE_PX = 0.2
MARGIN_PX = 10.0


@dataclass(frozen=True)
class Camera:
    """A known camera of one family and how its boards are posed.

    ``distance_mm`` and ``f_eq_mm`` place the boards (``generate_poses``); a wide
    family's boards are placed by field angle up to ``max_field_deg``, through
    the lens's mapping (:meth:`image_height_mm`).
    """

    family: str
    K: np.ndarray
    dist: np.ndarray
    distance_mm: float
    f_eq_mm: float
    xi: float | None = None
    max_field_deg: float | None = None

    def image_height_mm(self, theta: np.ndarray) -> np.ndarray:
        """Image height (mm) of field angles (rad), distortion left out."""
        f_mm = self.K[0, 0] * SENSOR_MM[0] / SIZE[0]
        if self.family == "omnidir":
            return f_mm * np.sin(theta) / (np.cos(theta) + self.xi)
        return f_mm * theta  # the fisheye's equidistant part

    @property
    def truth(self) -> dict[str, float]:
        """The intrinsics by name (:func:`intrinsic_names_for` order)."""
        vals = [self.K[0, 0], self.K[1, 1], self.K[0, 2], self.K[1, 2], *self.dist]
        if self.family == "omnidir":
            vals.append(self.xi)
        names = intrinsic_names_for(self.family, len(self.dist))
        return dict(zip(names, map(float, vals), strict=True))


def _k(f_px: float, cx: float, cy: float, aspect: float = 1.0) -> np.ndarray:
    return np.array([[f_px, 0.0, cx], [0.0, f_px * aspect, cy], [0.0, 0.0, 1.0]])


BROWN5 = np.array([-0.28, 0.11, 4e-4, -6e-4, -0.02])
CAMERAS = {
    "pinhole5": Camera("pinhole5", _k(1100.0, 643.2, 478.9, 0.998), BROWN5, 350.0, 22.0),
    "rational8": Camera(
        "rational8",
        _k(1100.0, 643.2, 478.9, 0.998),
        np.array([0.35, -0.05, 4e-4, -6e-4, 0.003, 0.62, -0.04, 0.01]),
        350.0,
        22.0,
    ),
    # a wide-angle lens with a tilted sensor (with the 22 mm lens above, s1-s4 and
    # the principal point are all but one direction: z-scores of 13 and 7 in cx, cy)
    "thinprism12": Camera(
        "thinprism12",
        _k(600.0, 643.2, 478.9, 0.998),
        np.r_[-0.3, 0.09, 4e-4, -6e-4, -0.01, 0.0, 0.0, 0.0, 1e-3, -2e-4, -8e-4, 1e-4],
        250.0,
        12.0,
    ),
    "fisheye": Camera(
        "fisheye",
        _k(500.0, 641.3, 478.2, 1.001),
        np.array([0.05, -0.01, 0.002, -0.0005]),
        300.0,
        10.0,
    ),
    "omnidir": Camera(
        "omnidir",
        _k(950.0, 641.3, 478.2, 1.001),
        np.array([-0.1, 0.02, 1e-4, -2e-4]),
        300.0,
        10.0,
        xi=0.9,
    ),
}
FAMILIES = tuple(CAMERAS)


def views(camera: Camera, seed: int, noise_px: float = NOISE_PX) -> list[Detection]:
    """``VIEWS`` boards of ``camera`` with every corner in the frame, and noise, seeded.

    Poses are drawn (``generate_poses``, this seed) until ``VIEWS`` of them image
    the whole board at least ``MARGIN_PX`` inside the frame.
    """
    wide = camera.max_field_deg is not None
    poses = generate_poses(
        BOARD,
        count=4 * VIEWS,
        distance_mm=camera.distance_mm,
        f_eq_mm=camera.f_eq_mm,
        sensor_size_mm=SENSOR_MM,
        seed=seed,
        image_height_mm=camera.image_height_mm if wide else None,
        max_field_rad=np.radians(camera.max_field_deg) if wide else None,
    )
    rng = np.random.default_rng(10_000 + seed)
    w, h = SIZE
    dets: list[Detection] = []
    for p in poses:
        rvec = cv2.Rodrigues(p.R)[0].ravel()
        px = project_points(
            camera.family, BOARD.corners_mm, rvec, p.t_mm, camera.K, camera.dist, camera.xi
        )
        inside = (px > MARGIN_PX).all() and (px[:, 0] < w - MARGIN_PX).all()
        if not (inside and (px[:, 1] < h - MARGIN_PX).all()):
            continue
        noisy = px + rng.normal(0.0, noise_px, px.shape)
        dets.append(Detection(f"v{len(dets):02d}", True, noisy, np.arange(len(px)), "", SIZE))
        if len(dets) == VIEWS:
            return dets
    raise RuntimeError(f"seed {seed}: only {len(dets)} of the poses keep the board in frame")


OPENCV_FLAGS = {
    "pinhole5": 0,
    "rational8": cv2.CALIB_RATIONAL_MODEL,
    "thinprism12": cv2.CALIB_RATIONAL_MODEL | cv2.CALIB_THIN_PRISM_MODEL,
}
"""``calibrateCamera`` flags of the families OpenCV reports ``stdDeviations`` for."""


def opencv_std(result: CalibrationResult, dets: list[Detection]) -> dict[str, float]:
    """OpenCV's own ``stdDeviations`` of the same solve (``calibrateCameraExtended``).

    Same views, flags and criteria as :func:`~camval.calibrate.opencv.calibrate_opencv`
    (so the same fit), named as ``result.std``.
    """
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    out = cv2.calibrateCameraExtended(
        [BOARD.corners_mm[d.ids].astype(np.float64) for d in dets],
        [d.corners_px.astype(np.float64) for d in dets],
        SIZE,
        None,
        None,
        flags=OPENCV_FLAGS[result.camera_model],
        criteria=crit,
    )
    names = list(result.std)
    return dict(zip(names, np.asarray(out[5]).ravel()[: len(names)].tolist(), strict=True))


def fit(family: str, seed: int, noise_px: float = NOISE_PX) -> CalibrationResult:
    """OpenCV's calibration of one seeded set of ``family``'s camera."""
    dets = views(CAMERAS[family], seed, noise_px)
    return calibrate_opencv(dets, BOARD.corners_mm, SIZE, camera_model=family)


def z_scores(result: CalibrationResult, std: dict[str, float] | None = None) -> dict[str, float]:
    """``(recovered - true) / σ`` of each intrinsic (σ: ``result.std`` unless given)."""
    std = result.std if std is None else std
    truth = CAMERAS[result.camera_model].truth
    got = [result.fx, result.fy, result.cx, result.cy, *result.dist]
    if result.camera_model == "omnidir":
        got.append(result.xi)
    return {n: (g - truth[n]) / std[n] for n, g in zip(truth, got, strict=True) if n in std}
