"""Distortion terms held at zero: the solve leaves them at zero and spends its views on the rest.

A lens whose mapping needs only k1 and k2 (a rotationally symmetric design) is
calibrated as pinhole5 with p1, p2 and k3 held. Held, those terms stay exactly
zero and carry no σ, the principal point's σ falls (tangential terms and the
principal point trade off), and the σ stays right: the z-scores of fx, fy, cx,
cy over 20 seeds have RMS in [0.7, 1.4] (the window of ``test_zscores.py``).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from camval.calibrate.opencv import CalibrationError, calibrate_opencv
from camval.calibrate.robust import calibrate_once
from camval.errors import CamvalError
from tests.calibrate import zscore_sets as zs

RADIAL = zs.Camera(
    "pinhole5", zs._k(1100.0, 643.2, 478.9, 0.998), np.array([-0.28, 0.11, 0, 0, 0]), 350.0, 22.0
)
# a 50 mm lens on the same sensor: a narrower field, where the tangential terms
# and the principal point trade off most
NARROW = zs.Camera(
    "pinhole5", zs._k(2695.0, 641.0, 480.5), np.array([-0.1, 0.18, 0, 0, 0]), 734.0, 50.0
)
HELD = ("k3", "p1", "p2")


def _fit(seed: int, held: tuple[str, ...] = HELD, camera: zs.Camera = RADIAL):
    dets = zs.views(camera, seed)
    return calibrate_opencv(dets, zs.BOARD.corners_mm, zs.SIZE, held_zero=held)


def test_held_terms_stay_zero_and_carry_no_sigma() -> None:
    res = _fit(0)
    assert res.held_zero == ("p1", "p2", "k3")
    assert res.dist[2] == 0.0 and res.dist[3] == 0.0 and res.dist[4] == 0.0
    assert res.std["p1"] == 0.0 and res.std["k3"] == 0.0
    assert res.std["k1"] > 0.0
    assert res.as_dict()["held_zero"] == ["p1", "p2", "k3"]


def test_holding_what_the_lens_lacks_narrows_the_principal_point() -> None:
    free, held = (_fit(1, terms, NARROW).std for terms in ((), HELD))
    sigma_free, sigma_held = (math.hypot(s["cx"], s["cy"]) for s in (free, held))
    assert sigma_held < 0.7 * sigma_free, (sigma_held, sigma_free)


def test_held_sigma_is_right_over_seeds() -> None:
    z = []
    for seed in range(20):
        res = _fit(seed)
        truth = dict(
            zip(("fx", "fy", "cx", "cy"), (1100.0, 1100.0 * 0.998, 643.2, 478.9), strict=True)
        )
        got = {"fx": res.fx, "fy": res.fy, "cx": res.cx, "cy": res.cy}
        z += [(got[n] - truth[n]) / res.std[n] for n in truth]
    rms = float(np.sqrt(np.mean(np.square(z))))
    assert 0.7 <= rms <= 1.4, rms


@pytest.mark.parametrize(
    ("model", "held", "words"),
    [
        ("fisheye", ("k3",), "pinhole5"),
        ("pinhole5", ("k4",), "cannot hold k4"),
        ("pinhole5", ("p1",), "together"),
    ],
)
def test_terms_that_cannot_be_held_are_named(model: str, held: tuple[str, ...], words: str) -> None:
    dets = zs.views(RADIAL, 0)
    with pytest.raises(CalibrationError, match=words):
        calibrate_opencv(dets, zs.BOARD.corners_mm, zs.SIZE, camera_model=model, held_zero=held)


def test_torch_solver_does_not_hold_terms() -> None:
    dets = zs.views(RADIAL, 0)
    with pytest.raises(CamvalError, match="opencv solver"):
        calibrate_once(dets, zs.BOARD.corners_mm, zs.SIZE, solver="torch", held_zero=HELD)
