"""View sets for cross-validation's prediction: right models, wrong ones, planted causes.

Right models: the pinhole5 and fisheye cameras of :mod:`tests.calibrate.zscore_sets`
(corners by ``cv2.projectPoints`` and ``cv2.fisheye.projectPoints`` through
``project_points``, 14 seeded ``generate_poses`` views of
``checkerboard_9x6_20mm``, iid Gaussian noise). A wrong model: a wide fisheye
(boards out to 70° of field) calibrated as pinhole5. Planted causes for the
residual checks: a bent board, heavy-tailed corner noise, views noisier than
the rest, corner errors that are fields over each view; and corners detected on
camval's renders of the double-Gauss with their truth. Used by
``tests/calibrate/test_crossval_prediction.py`` and
``benchmarks/crossval_prediction.py``.
"""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np

from camval.calibrate.corner_errors import CornerErrorModel
from camval.calibrate.opencv import project_points
from camval.detect.checkerboard import Detection
from tests.calibrate import zscore_sets as zs

BOARD, SIZE = zs.BOARD, zs.SIZE

WIDE_FISHEYE = zs.Camera(
    "fisheye",
    zs._k(500.0, 641.3, 478.2, 1.001),
    np.array([0.05, -0.01, 0.002, -0.0005]),
    250.0,
    10.0,
    max_field_deg=70.0,
)
"""The fisheye of ``zscore_sets`` with boards placed by field angle out to 70°."""

VIEW_FIELD = CornerErrorModel(iid_px=0.1, view_px=0.15, view_length_px=200.0)
"""Corner errors with a field over each view (``test_zscores``'s FIELD)."""


def right_model(family: str, seed: int) -> list[Detection]:
    """14 views of ``family``'s camera, 0.2 px iid noise (``zscore_sets.views``)."""
    return zs.views(zs.CAMERAS[family], 200 + seed)


def wrong_model(seed: int) -> list[Detection]:
    """14 views of the wide fisheye, 0.1 px iid noise: a pinhole5 cannot follow it."""
    return zs.views(WIDE_FISHEYE, 200 + seed, noise_px=0.1)


def with_errors(seed: int, errors: CornerErrorModel) -> list[Detection]:
    """The pinhole5 views (no noise) plus errors drawn from ``errors``, seeded."""
    clean = zs.views(zs.CAMERAS["pinhole5"], 200 + seed, noise_px=0.0)
    C = errors.covariance([d.corners_px for d in clean])
    e = np.linalg.cholesky(C) @ np.random.default_rng(700 + seed).normal(size=(len(C), 2))
    parts = np.split(e, np.cumsum([len(d.corners_px) for d in clean])[:-1])
    return [replace(d, corners_px=d.corners_px + p) for d, p in zip(clean, parts, strict=True)]


def bent_board(seed: int, sag_mm: float = 0.6) -> list[Detection]:
    """The pinhole5 camera's views of a board bent to ``sag_mm`` at its corners, 0.2 px noise.

    The board's z is ``sag_mm (x̂² + ŷ²) / 2`` (x̂, ŷ from -1 to 1 over the corners);
    the calibration is told it is flat.
    """
    cam = zs.CAMERAS["pinhole5"]
    flat = zs.views(cam, 200 + seed, noise_px=0.0)
    xy = BOARD.corners_mm[:, :2] - BOARD.corners_mm[:, :2].mean(axis=0)
    xy /= np.abs(xy).max(axis=0)
    bent = BOARD.corners_mm.copy()
    bent[:, 2] = sag_mm * (xy[:, 0] ** 2 + xy[:, 1] ** 2) / 2
    rng = np.random.default_rng(900 + seed)
    out = []
    for d in flat:
        # the flat board's pose, recovered from its exact corners
        _, rvec, tvec = cv2.solvePnP(BOARD.corners_mm, d.corners_px, cam.K, cam.dist)
        px = project_points("pinhole5", bent, rvec.ravel(), tvec.ravel(), cam.K, cam.dist)
        out.append(replace(d, corners_px=px + rng.normal(0.0, zs.NOISE_PX, px.shape)))
    return out


def heavy_tails(seed: int) -> list[Detection]:
    """The pinhole5 views with 0.1 px noise, and 10 % of the corners 0.6 px off."""
    clean = zs.views(zs.CAMERAS["pinhole5"], 200 + seed, noise_px=0.0)
    rng = np.random.default_rng(800 + seed)
    out = []
    for d in clean:
        sigma = np.where(rng.random(len(d.corners_px)) < 0.1, 0.6, 0.1)[:, None]
        out.append(replace(d, corners_px=d.corners_px + sigma * rng.normal(size=(len(sigma), 2))))
    return out


def noisy_views(seed: int, views: tuple[int, ...] = (2, 7, 11)) -> list[Detection]:
    """The pinhole5 views with 0.15 px noise, those in ``views`` 0.4 px.

    (Under the robust calibration's 3x the median RMS, which would drop them.)
    """
    clean = zs.views(zs.CAMERAS["pinhole5"], 200 + seed, noise_px=0.0)
    rng = np.random.default_rng(600 + seed)
    return [
        replace(d, corners_px=d.corners_px + rng.normal(0.0, 0.4 if k in views else 0.15, (54, 2)))
        for k, d in enumerate(clean)
    ]


def rendered_set(seed: int, views: int = 14, spp: int = 4):
    """Corners detected on camval's geometric renders of the double-Gauss, with their truth.

    640 x 480 px of 40 µm, f/5.6, ``spp`` samples per pixel, seeded poses and noise.
    Returns ``(detections, truth_px, image_size)``: the found views' detections
    and their true corners (N, 2) each.
    """
    from camval.detect.checkerboard import detect_checkerboard
    from camval.optics import load_lens
    from camval.scene.views import render_views
    from camval.sensor.spec import SensorModel

    sensor = SensorModel(width_px=640, height_px=480, pixel_pitch_um=40.0)
    rs = render_views(
        load_lens("dgauss.50mm"),
        BOARD,
        sensor=sensor,
        model="geometric",
        n_poses=views,
        spp=spp,
        f_number=5.6,
        seed=seed,
    )
    dets, truth = [], []
    for k, v in enumerate(rs.views):
        d = detect_checkerboard(v.dn, BOARD.inner_corners, name=f"view_{k:02d}")
        if d.found:
            dets.append(d)
            truth.append(np.asarray(v.corners_px)[d.ids])
    return dets, truth, (640, 480)
