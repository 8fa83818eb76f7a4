"""A validation derives each lens setting's paraxial data and tracer geometry once.

The settings are keyed as :func:`camval.trace.system.optical_system` resolves them
(the lens file's defaults filled in). The focus search of the board placement
visits several focus settings; each is derived once, and so is every other
setting the walk uses.
"""

from __future__ import annotations

import sys
import threading
from collections import Counter

import camval.optics.paraxial as paraxial
import camval.trace.tracer as tracer
from camval.optics.library import load_lens
from camval.validate.run import validate


def _derivations(run):
    """Count paraxial analyses by resolved setting and geometries by paraxial data."""
    settings: Counter = Counter()
    geometries: Counter = Counter()
    keep = []  # the paraxial data counted stay alive, so their ids stay theirs

    def profile(frame, event, arg):
        if event != "call":
            return
        if frame.f_code is paraxial.paraxial_analysis.__code__:
            a = frame.f_locals
            p = a["prescription"]
            settings[
                (
                    id(p),
                    float(
                        p.reference_wavelength_nm
                        if a["wavelength_nm"] is None
                        else a["wavelength_nm"]
                    ),
                    float(p.focus_mm if a["focus_mm"] is None else a["focus_mm"]),
                    p.f_number if a["f_number"] is None else float(a["f_number"]),
                    str(a["dtype"]),
                )
            ] += 1
        elif frame.f_code is tracer.lens_geometry.__code__:
            keep.append(frame.f_locals["paraxial"])
            geometries[id(frame.f_locals["paraxial"])] += 1

    threading.setprofile(profile)
    sys.setprofile(profile)
    try:
        run()
    finally:
        sys.setprofile(None)
        threading.setprofile(None)
    return settings, geometries


def test_a_validation_derives_each_setting_once():
    lens = load_lens("dgauss.50mm")
    settings, geometries = _derivations(
        lambda: validate(lens, size=(320, 240), pixel_um=80.0, poses=6, spp=4, f_number=5.6)
    )
    assert settings and geometries
    again = {k: n for k, n in settings.items() if n > 1}
    assert not again, again
    assert max(geometries.values()) == 1, geometries


def test_the_count_sees_a_second_derivation():
    # the counter itself: two analyses of one setting are counted twice
    lens = load_lens("dgauss.50mm")
    settings, _ = _derivations(
        lambda: [paraxial.paraxial_analysis(lens, f_number=8.0) for _ in range(2)]
    )
    assert list(settings.values()) == [2]
