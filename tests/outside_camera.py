"""Board images made outside camval: a known pinhole + Brown camera through OpenCV's own model."""

from __future__ import annotations

import math

import cv2
import numpy as np


def brown_set(count: int, seed: int = 0, size: tuple[int, int] = (960, 720), supersample: int = 3):
    """Boards through a known pinhole + Brown camera (OpenCV's model, made here).

    Every pixel is supersampled through ``undistortPoints`` onto the board plane,
    blurred by a Gaussian of 0.7 px and given 8-bit noise; truth is
    ``projectPoints`` of the corners. Nothing of camval's renderer is used.
    """
    w, h = size
    s = w / 960
    K = np.array([[820.0 * s, 0, 483.7 * s], [0, 818.5 * s, 355.2 * s], [0, 0, 1]])
    dist = np.array([-0.28, 0.11, 4e-4, -6e-4, -0.02])
    cols, rows, sq = 9, 6, 25.0
    obj = np.array([[i * sq, j * sq, 0.0] for j in range(rows) for i in range(cols)])
    centre = obj.mean(axis=0)
    rng = np.random.default_rng(seed)
    sub = (np.arange(supersample) + 0.5) / supersample - 0.5
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    # sub-sample points of every pixel (pixel centres at integers), row-major
    pu = u[:, :, None, None] + sub[None, None, None, :]
    pv = v[:, :, None, None] + sub[None, None, :, None]
    pu, pv = np.broadcast_arrays(pu, pv)
    pts = np.stack([pu, pv], -1).reshape(-1, 1, 2)
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 60, 1e-12)
    rays = cv2.undistortPoints(pts, K, dist, criteria=crit).reshape(-1, 2)
    # the inverse must be exact where the images are made: project a sample back
    back, _ = cv2.projectPoints(
        np.c_[rays[::997], np.ones(len(rays[::997]))], np.zeros(3), np.zeros(3), K, dist
    )
    assert np.abs(back.reshape(-1, 2) - pts[::997, 0]).max() < 1e-6
    images, truths = [], []
    while len(images) < count:
        ax = rng.normal(size=3)
        ax /= np.linalg.norm(ax)
        angle = math.radians(rng.uniform(10, 45))
        R, _ = cv2.Rodrigues(ax * angle)
        z = rng.uniform(380, 560)
        shift = rng.uniform(-0.28, 0.28, 2) * z
        t = np.array([shift[0], shift[1], z]) - R @ centre
        truth, _ = cv2.projectPoints(obj, cv2.Rodrigues(R)[0], t, K, dist)
        truth = truth.reshape(-1, 2)
        if not (
            np.all(truth > 25) and np.all(truth[:, 0] < w - 25) and np.all(truth[:, 1] < h - 25)
        ):
            continue
        # ray (x, y, 1) meets the board plane n . (p - t) = 0
        n = R[:, 2]
        denom = rays[:, 0] * n[0] + rays[:, 1] * n[1] + n[2]
        s = (n @ t) / denom
        p = np.stack([rays[:, 0] * s, rays[:, 1] * s, s], -1) - t
        b = p @ R  # board coordinates
        i = np.floor(b[:, 0] / sq + 1)
        j = np.floor(b[:, 1] / sq + 1)
        on = (i >= 0) & (i <= cols) & (j >= 0) & (j <= rows)
        black = on & ((i + j) % 2 == 0)
        value = np.where(black, 0.08, 0.92).reshape(h, w, supersample**2).mean(axis=-1)
        value = cv2.GaussianBlur(value, (0, 0), 0.7)
        value = value + rng.normal(0, 0.01, value.shape)
        images.append(np.clip(np.rint(value * 255), 0, 255).astype(np.uint8))
        truths.append(truth)
    return {
        "name": f"brown-{w}x{h}",
        "images": images,
        "names": [f"view_{k:02d}" for k in range(count)],
        "pattern": (cols, rows),
        "obj": obj,
        "truth": truths,
        "K": K,
        "size": (w, h),
    }
