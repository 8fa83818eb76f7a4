from __future__ import annotations

import numpy as np
import pytest

from camval.errors import GlassError
from camval.optics.glass import (
    CATALOG,
    LAMBDA_C_NM,
    LAMBDA_D_NM,
    LAMBDA_F_NM,
    Material,
    abbe_index,
    lookup_glass,
    nearest_glass,
)


@pytest.mark.parametrize("name", [g.name for g in CATALOG.values() if g.sellmeier])
def test_sellmeier_reproduces_catalog_nd_vd(name):
    m = Material.from_catalog(name)
    nd, nf, nc = m.index(np.array([LAMBDA_D_NM, LAMBDA_F_NM, LAMBDA_C_NM]))
    assert nd == pytest.approx(m.n_d, abs=1e-5)
    assert (nd - 1) / (nf - nc) == pytest.approx(m.V_d, abs=0.02)


def test_abbe_model_exact_at_d_and_principal_dispersion():
    nd, vd = 1.67, 47.11
    n = abbe_index(nd, vd, np.array([LAMBDA_D_NM, LAMBDA_F_NM, LAMBDA_C_NM]))
    assert n[0] == pytest.approx(nd, abs=1e-15)
    assert (n[0] - 1) / (n[1] - n[2]) == pytest.approx(vd, rel=1e-12)
    assert n[1] > n[0] > n[2]  # normal dispersion


def test_abbe_model_close_to_sellmeier_in_the_visible():
    bk7 = Material.from_catalog("N-BK7")
    model = Material(n_d=bk7.n_d, V_d=bk7.V_d)
    lam = np.linspace(450, 700, 26)
    assert np.max(np.abs(model.index(lam) - bk7.index(lam))) < 1.5e-3


def test_no_dispersion_without_abbe_number():
    m = Material(1.6)
    assert np.all(m.index(np.array([400.0, 600.0, 800.0])) == 1.6)


def test_unknown_glass_names_close_matches():
    with pytest.raises(GlassError, match="N-BK7"):
        lookup_glass("NBK7")
    assert lookup_glass("n-bk7").name == "N-BK7"


def test_nearest_glass_by_nd():
    assert nearest_glass(1.67).name == "N-BAF10"
    assert nearest_glass(1.5168).name == "N-BK7"
