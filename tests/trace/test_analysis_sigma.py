"""The falloff's own 1σ where a lens file's clear apertures are estimates."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from camval.optics import load_lens
from camval.trace.analysis import aperture_sigma, relative_illumination


def test_no_estimate_no_sigma():
    p = load_lens("dgauss.50mm")
    assert p.semi_diameter_rel_sigma == 0
    assert not aperture_sigma(p, heights=5, samples=16).any()


def test_the_sigma_is_the_falloff_change_of_narrowed_apertures():
    p = load_lens("canon.ef50mm.f1.8")
    kw = {"heights": 7, "max_height_mm": 21.6, "f_number": 1.8, "samples": 32, "seed": 3}
    sigma = aperture_sigma(p, **kw)
    # independently: narrow every aperture but the stop's by the file's 5 % by hand
    narrowed = replace(
        p,
        surfaces=tuple(
            s if s.is_stop else replace(s, semi_diameter_mm=0.95 * s.semi_diameter_mm)
            for s in p.surfaces
        ),
    )
    a = relative_illumination(p, **kw).relative_illumination
    b = relative_illumination(narrowed, **kw).relative_illumination
    np.testing.assert_allclose(sigma, np.abs(a - b), atol=1e-15)
    # wide open the mounts vignette the corner; stopped down they do not
    assert sigma[0] == 0 and sigma[-1] > 0.02
    # (the pupil's sample box moves with the apertures: 128 x 128 samples keep the
    # sampling noise of the difference under 0.005)
    assert aperture_sigma(p, **{**kw, "f_number": 8.0, "samples": 128}).max() < 0.01
