"""Which camera model validate calibrates: the cheapest family that holds the real mapping."""

from __future__ import annotations

from camval.errors import CamvalError
from camval.models.camera_fit import MODEL_FAMILIES, CameraModelTable, fit_camera_models
from camval.sensor.spec import SensorModel
from camval.trace.system import OpticalSystem

__all__ = [
    "AUTO_CAMERA_TOLERANCE_PX",
    "CALIBRATED_FAMILIES",
    "VALIDATE_FITS",
    "choose_camera_model",
    "held_zero_terms",
]

# The camera-model families validate calibrates, each with the fitted families
# (camval.models.camera_fit.MODEL_FAMILIES) it contains: a calibration frees all of
# its family's terms, so a fit that needs fewer (pinhole_k1k2) is calibrated as the
# smallest family that holds it.
CALIBRATED_FAMILIES: dict[str, tuple[str, ...]] = {
    "pinhole5": ("pinhole0", "pinhole_k1", "pinhole_k1k2", "pinhole5"),
    "fisheye": ("fisheye",),
    "rational8": ("rational8",),
}

# The fits validate's tables hold: OpenCV's families (validate calibrates with OpenCV;
# the central models OpenCV lacks are for calibrate and lens camera-models)
VALIDATE_FITS = tuple(n for n in MODEL_FAMILIES if n not in ("ds", "eucm", "splined"))

# Largest model error (px, anywhere on the sensor) that --camera-model auto accepts:
# a tenth of the smallest mapping floor validate measures (0.15 px RMS, wide-angle),
# so the model's own error stays out of the comparisons.
AUTO_CAMERA_TOLERANCE_PX = 0.1


def choose_camera_model(
    system: OpticalSystem,
    sensor: SensorModel,
    distance_mm: float | None = None,
    tolerance_px: float = AUTO_CAMERA_TOLERANCE_PX,
) -> tuple[str, str, CameraModelTable]:
    """Return the family validate calibrates for this lens and sensor, why, and the fit.

    Every camera-model family is fitted to the prescription's real chief-ray
    mapping over the whole sensor (:func:`camval.models.camera_fit.fit_camera_models`,
    at the comparisons' object distance). The choice is the calibrated family of
    :data:`CALIBRATED_FAMILIES` holding the cheapest fit (fewest parameters) that is
    monotonic and within ``tolerance_px`` everywhere; where no fit is, the family
    whose fit has the smallest largest residual, and the reason says so.

    Parameters
    ----------
    system : OpticalSystem
        The lens at the focus and f-number of the run.
    sensor : SensorModel
    distance_mm : float, optional
        Object distance from the paraxial entrance pupil, mm (default: the focused
        object plane).
    tolerance_px : float
        Largest model error accepted, px.

    Returns
    -------
    family : str
        A key of :data:`CALIBRATED_FAMILIES`.
    reason : str
    table : CameraModelTable
    """
    table = fit_camera_models(
        system,
        sensor,
        distances_mm=None if distance_mm is None else [distance_mm],
        tolerance_px=tolerance_px,
        models=VALIDATE_FITS,
    )
    family_of = {fit: fam for fam, fits in CALIBRATED_FAMILIES.items() for fit in fits}
    usable = [m for m in table.models if m.name in family_of and m.usable]
    good = [m for m in usable if m.monotonic and m.max_residual_px <= tolerance_px]
    if good:
        best = min(good, key=lambda m: m.parameter_count)
        family = family_of[best.name]
        why = (
            f"camera-model fit: {best.name} holds the real mapping to "
            f"{best.max_residual_px:.2g} px ({tolerance_px:g} px asked) with "
            f"{best.parameter_count} parameters"
        )
        if best.name != family:
            why += (
                f"; calibrated as {family}, the smallest family validate calibrates that holds it"
            )
        return family, why, table
    if not usable:
        raise CamvalError(
            f"{system.name}: no camera-model family can image this lens on this sensor"
        )
    best = min(usable, key=lambda m: m.max_residual_px)
    family = family_of[best.name]
    why = (
        f"camera-model fit: no family validate calibrates holds the real mapping to "
        f"{tolerance_px:g} px; {family} comes closest ({best.name}, "
        f"{best.max_residual_px:.3g} px)"
    )
    return family, why, table


def held_zero_terms(family: str, table: CameraModelTable | None, solver: str) -> tuple[str, ...]:
    """Return the ``pinhole5`` terms a calibration holds at zero: those the lens does not need.

    Where the cheapest fit that holds the lens's real mapping (the table's
    recommendation) is a smaller pinhole family (``pinhole_k1k2`` of a
    rotationally symmetric design), its missing terms are held at zero, so that
    the views are not spent on terms the lens does not have (the tangential terms
    trade off with the principal point). None with a family asked for (no
    table), another family, or the torch solver (which holds none).
    """
    if table is None or family != "pinhole5" or solver != "opencv":
        return ()
    name = table.recommended
    if name not in CALIBRATED_FAMILIES["pinhole5"]:
        return ()
    free = MODEL_FAMILIES[name][1]
    return tuple(n for n in ("k1", "k2", "p1", "p2", "k3") if n not in free)
