"""Refractive index of optical glass as a function of wavelength.

Two models:

* **Abbe model** for a glass given only by its d-line index ``n_d`` and Abbe
  number ``V_d``: a two-term Cauchy law ``n(λ) = A + B / λ²`` whose constants are
  fixed by ``n(λ_d) = n_d`` and ``n(λ_F) - n(λ_C) = (n_d - 1) / V_d``. It is exact
  at the d line and reproduces the principal dispersion exactly; between 450 and
  700 nm it stays within about 1e-3 of a real glass's Sellmeier curve.
* **Sellmeier** ``n² = 1 + Σ B_i λ² / (λ² - C_i)`` (λ in µm) for the small built-in
  catalog below. Coefficients are the manufacturers' published values; a test
  checks that each reproduces the catalog's nominal ``n_d`` and ``V_d``.

The catalog also lists nominal (n_d, V_d) of common glasses without Sellmeier
coefficients; those use the Abbe model. It serves for naming glasses in lens files
and for picking the nearest catalog glass to an index that a source gives alone.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass

import numpy as np

from camval.errors import GlassError

__all__ = [
    "CATALOG",
    "LAMBDA_C_NM",
    "LAMBDA_D_NM",
    "LAMBDA_F_NM",
    "CatalogGlass",
    "Material",
    "abbe_index",
    "lookup_glass",
    "nearest_glass",
]

LAMBDA_D_NM = 587.5618  # helium d line
LAMBDA_F_NM = 486.1327  # hydrogen F line
LAMBDA_C_NM = 656.2725  # hydrogen C line


@dataclass(frozen=True)
class CatalogGlass:
    """A catalog glass: nominal constants and, where known, Sellmeier coefficients.

    Attributes
    ----------
    name : str
        Manufacturer's name, e.g. ``"N-BK7"``.
    n_d, V_d : float
        Nominal d-line index and Abbe number from the catalog.
    sellmeier : tuple of 6 floats or None
        ``(B1, B2, B3, C1, C2, C3)`` with C in µm², or None (Abbe model is used).
    maker : str
        Catalog the constants come from.
    """

    name: str
    n_d: float
    V_d: float
    sellmeier: tuple[float, float, float, float, float, float] | None = None
    maker: str = "SCHOTT"


def _sellmeier_index(coeffs: tuple[float, ...], wavelength_nm: np.ndarray) -> np.ndarray:
    b1, b2, b3, c1, c2, c3 = coeffs
    lam2 = (wavelength_nm / 1000.0) ** 2
    n2 = 1.0 + b1 * lam2 / (lam2 - c1) + b2 * lam2 / (lam2 - c2) + b3 * lam2 / (lam2 - c3)
    return np.sqrt(n2)


def abbe_index(n_d: float, V_d: float, wavelength_nm: np.ndarray | float) -> np.ndarray:
    """Index of a glass known by (n_d, V_d), from the two-term Cauchy model.

    Parameters
    ----------
    n_d : float
        Index at the helium d line (587.5618 nm).
    V_d : float
        Abbe number ``(n_d - 1) / (n_F - n_C)``; ``inf`` means no dispersion.
    wavelength_nm : float or ndarray of shape (...)
        Vacuum wavelength in nm.

    Returns
    -------
    ndarray of shape (...)
        Refractive index at each wavelength.
    """
    lam = np.asarray(wavelength_nm, dtype=float)
    if not np.isfinite(V_d):
        return np.full_like(lam, n_d)
    b = (n_d - 1.0) / V_d / (LAMBDA_F_NM**-2 - LAMBDA_C_NM**-2)
    return n_d + b * (lam**-2 - LAMBDA_D_NM**-2)


# Sellmeier coefficients: SCHOTT optical glass data sheets; fused silica: Malitson 1965.
CATALOG: dict[str, CatalogGlass] = {
    g.name.upper(): g
    for g in (
        CatalogGlass(
            "N-BK7",
            1.51680,
            64.17,
            (1.03961212, 0.231792344, 1.01046945, 0.00600069867, 0.0200179144, 103.560653),
        ),
        CatalogGlass(
            "N-BAK1",
            1.57250,
            57.55,
            (1.12365662, 0.309276848, 0.881511957, 0.00644742752, 0.0222284402, 107.297751),
        ),
        CatalogGlass(
            "N-SK16",
            1.62041,
            60.32,
            (1.34317774, 0.241144399, 0.994317969, 0.00704687339, 0.0229005, 92.7508526),
        ),
        CatalogGlass(
            "N-BAF10",
            1.67003,
            47.11,
            (1.5851495, 0.143559385, 1.08521269, 0.00926681282, 0.0424489805, 105.613573),
        ),
        CatalogGlass(
            "F2",
            1.62004,
            36.37,
            (1.34533359, 0.209073176, 0.937357162, 0.00997743871, 0.0470450767, 111.886764),
        ),
        CatalogGlass(
            "N-SF2",
            1.64769,
            33.82,
            (1.47343127, 0.163681849, 1.36920899, 0.0109019098, 0.0585683687, 127.404933),
        ),
        CatalogGlass(
            "N-SF5",
            1.67270,
            32.25,
            (1.52481889, 0.187085527, 1.42729015, 0.011254756, 0.0588995392, 129.141675),
        ),
        CatalogGlass(
            "SF11",
            1.78472,
            25.68,
            (1.73759695, 0.313747346, 1.89878101, 0.013188707, 0.0623068142, 155.23629),
        ),
        CatalogGlass(
            "N-SF6",
            1.80518,
            25.36,
            (1.77931763, 0.338149866, 2.08734474, 0.0133714182, 0.0617533621, 174.01759),
        ),
        CatalogGlass(
            "N-LASF9",
            1.85025,
            32.17,
            (2.00029547, 0.298926886, 1.80691843, 0.0121426017, 0.0538736236, 156.530829),
        ),
        CatalogGlass(
            "FUSED-SILICA",
            1.45846,
            67.82,
            (0.6961663, 0.4079426, 0.8974794, 0.0684043**2, 0.1162414**2, 9.896161**2),
            maker="Malitson 1965",
        ),
        # Nominal constants only (Abbe model).
        CatalogGlass("N-K5", 1.52249, 59.48),
        CatalogGlass("N-KF9", 1.52346, 51.54),
        CatalogGlass("N-BAK4", 1.56883, 55.98),
        CatalogGlass("N-BALF4", 1.57956, 53.87),
        CatalogGlass("N-SK5", 1.58913, 61.27),
        CatalogGlass("N-SK14", 1.60311, 60.60),
        CatalogGlass("N-BAF4", 1.60568, 43.72),
        CatalogGlass("N-SK2", 1.60738, 56.65),
        CatalogGlass("N-SK4", 1.61272, 58.63),
        CatalogGlass("N-KZFS4", 1.61336, 44.49),
        CatalogGlass("N-SSK8", 1.61773, 49.83),
        CatalogGlass("N-SSK2", 1.62229, 53.27),
        CatalogGlass("N-LAK22", 1.65113, 55.89),
        CatalogGlass("N-BAF51", 1.65224, 44.96),
        CatalogGlass("N-SSK5", 1.65844, 50.88),
        CatalogGlass("N-LAK12", 1.67790, 55.20),
        CatalogGlass("N-SF8", 1.68894, 31.31),
        CatalogGlass("N-LAK9", 1.69100, 54.71),
        CatalogGlass("N-LAK14", 1.69680, 55.41),
        CatalogGlass("N-SF15", 1.69892, 30.20),
        CatalogGlass("N-BASF64", 1.70400, 39.38),
        CatalogGlass("N-LAK8", 1.71300, 53.83),
        CatalogGlass("N-SF1", 1.71736, 29.62),
        CatalogGlass("N-LAK10", 1.72003, 50.62),
        CatalogGlass("N-SF10", 1.72828, 28.53),
        CatalogGlass("N-LAF2", 1.74397, 44.85),
        CatalogGlass("N-SF4", 1.75513, 27.38),
        CatalogGlass("N-LAF34", 1.77250, 49.62),
        CatalogGlass("N-LAF21", 1.78800, 47.49),
        CatalogGlass("N-LASF44", 1.80420, 46.50),
        CatalogGlass("N-SF57", 1.84666, 23.78),
    )
}


def lookup_glass(name: str) -> CatalogGlass:
    """Return the catalog glass of that name (case-insensitive).

    Raises
    ------
    GlassError
        If the name is not in the catalog; the message lists the closest names.
    """
    key = name.strip().upper()
    if key in CATALOG:
        return CATALOG[key]
    close = difflib.get_close_matches(key, list(CATALOG), n=3, cutoff=0.5)
    hint = f" (did you mean {', '.join(close)}?)" if close else ""
    raise GlassError(
        None,
        f"unknown glass {name!r}{hint}; give material = {{ n_d = ..., V_d = ... }} "
        f"or one of: {', '.join(sorted(CATALOG))}",
    )


def nearest_glass(n_d: float) -> CatalogGlass:
    """Return the catalog glass whose nominal n_d is nearest to ``n_d``."""
    return min(CATALOG.values(), key=lambda g: (abs(g.n_d - n_d), g.name))


@dataclass(frozen=True)
class Material:
    """The medium that follows a surface.

    Attributes
    ----------
    n_d : float
        d-line index (1.0 for air).
    V_d : float
        Abbe number; ``inf`` for a medium without dispersion (air, or a glass
        whose source gives one index only).
    glass : str or None
        Catalog glass name when the material is a catalog glass (its Sellmeier
        curve is then used), else None.
    note : str
        Free text kept with the lens file, e.g. where V_d was taken from.
    """

    n_d: float
    V_d: float = float("inf")
    glass: str | None = None
    note: str = ""

    @property
    def is_air(self) -> bool:
        """True for air (n_d = 1, no dispersion)."""
        return self.n_d == 1.0 and self.glass is None

    def index(self, wavelength_nm: np.ndarray | float) -> np.ndarray:
        """Refractive index at ``wavelength_nm`` (nm), shape of the input.

        Air is taken as index 1 at every wavelength (lens prescriptions are
        written relative to air, as in optical design programs).
        """
        if self.glass is not None:
            cat = CATALOG[self.glass.upper()]
            if cat.sellmeier is not None:
                return _sellmeier_index(cat.sellmeier, np.asarray(wavelength_nm, float))
        return abbe_index(self.n_d, self.V_d, wavelength_nm)

    @classmethod
    def from_catalog(cls, name: str, note: str = "") -> Material:
        """Material of a catalog glass (raises GlassError for an unknown name)."""
        g = lookup_glass(name)
        return cls(n_d=g.n_d, V_d=g.V_d, glass=g.name, note=note)


AIR = Material(1.0)
