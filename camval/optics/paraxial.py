"""First-order (paraxial) optics of a prescription by y-nu ray tracing.

Everything camval compares calibrations with starts here: focal lengths, cardinal
points, pupils, f-numbers, focusing and the pinhole-equivalent focal length
``f_eq`` of DESIGN.md.

Frame: the lens frame, z along the optical axis toward the image, z = 0 at the
first vertex, lengths in mm. Object and image space are air (the prescription
checks the image side; object space is air by definition).

The trace, per surface k with curvature ``c_k`` and indices ``n_k`` before and
``n_k'`` after::

    refraction:  n_k' u_k' = n_k u_k - y_k c_k (n_k' - n_k)
    transfer:    y_{k+1}   = y_k + t_k u_k'

Two base rays span every paraxial ray: ``a`` (y = 1, u = 0 at the first vertex)
and ``b`` (y = 0, u = 1). Every quantity below is a ratio of their heights and
slopes, which is exact in first-order optics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from camval.errors import FocusError
from camval.optics.prescription import Prescription

__all__ = [
    "ParaxialData",
    "ParaxialRays",
    "Pupil",
    "paraxial_analysis",
    "trace_paraxial",
    "unit_focus_image_distance_mm",
]


@dataclass(frozen=True)
class ParaxialRays:
    """Heights and slopes of paraxial rays at every surface.

    Attributes
    ----------
    y_mm : ndarray of shape (N, R)
        Height of each of R rays at each of N surface vertices, mm.
    u_after : ndarray of shape (N, R)
        Slope (angle, rad) of each ray after each surface.
    n_after : ndarray of shape (N,)
        Index after each surface.
    u_before_first : ndarray of shape (R,)
        Object-space slope of each ray.
    """

    y_mm: np.ndarray
    u_after: np.ndarray
    n_after: np.ndarray
    u_before_first: np.ndarray


MARKED_F_NUMBER_SLACK = 0.015
"""How far below the wide-open f-number an asked f-number may be and still mean wide open
(relative): marked f-numbers round powers of sqrt 2 (f/2.8 for 2.83, f/5.6 for 5.66)."""


def trace_paraxial(
    prescription: Prescription,
    y0_mm: np.ndarray,
    u0: np.ndarray,
    *,
    wavelength_nm: float | None = None,
    dtype: np.dtype | type = np.float64,
) -> ParaxialRays:
    """Trace paraxial rays from object space through every surface.

    Parameters
    ----------
    prescription : Prescription
    y0_mm : ndarray of shape (R,)
        Ray heights at the first vertex plane, mm.
    u0 : ndarray of shape (R,)
        Ray slopes in object space (air), rad.
    wavelength_nm : float, optional
        Default: the prescription's reference wavelength.
    dtype : numpy dtype
        float64 (reference) or float32.

    Returns
    -------
    ParaxialRays
    """
    lam = prescription.reference_wavelength_nm if wavelength_nm is None else wavelength_nm
    n = prescription.indices(lam).astype(dtype)
    c = np.array([s.paraxial_curvature_per_mm for s in prescription.surfaces], dtype=dtype)
    t = np.array([s.thickness_mm for s in prescription.surfaces], dtype=dtype)
    y = np.asarray(y0_mm, dtype=dtype).copy()
    nu = n[0] * np.asarray(u0, dtype=dtype)
    ys, us = [], []
    count = len(prescription.surfaces)
    for k in range(count):
        # Refract at surface `k`, then transfer to the next vertex
        nu = nu - y * c[k] * (n[k + 1] - n[k])
        ys.append(y.copy())
        us.append(nu / n[k + 1])
        if k < count - 1:
            y = y + t[k] * nu / n[k + 1]
    return ParaxialRays(
        y_mm=np.stack(ys),
        u_after=np.stack(us),
        n_after=n[1:],
        u_before_first=np.asarray(u0, dtype=dtype),
    )


@dataclass(frozen=True)
class Pupil:
    """A pupil: axial position and diameter.

    Attributes
    ----------
    z_mm : float
        Position along the axis, mm: the entrance pupil from the first vertex, the
        exit pupil from the last vertex, positive toward the image.
    diameter_mm : float
        Paraxial diameter at the current stop setting, mm.
    """

    z_mm: float
    diameter_mm: float


@dataclass(frozen=True)
class ParaxialData:
    """First-order properties of a lens at one wavelength, focus and stop setting.

    Lengths in mm along the lens frame's axis. "From the first vertex" and "from
    the last vertex" are signed, positive toward the image.

    Attributes
    ----------
    name : str
        Lens name.
    wavelength_nm : float
        Wavelength of the trace.
    efl_mm : float
        Effective focal length.
    bfl_mm : float
        Back focal length: last vertex to the rear focal point.
    ffl_mm : float
        Front focal length: front focal point to the first vertex (positive when
        the front focal point lies in front of the lens, the mirror of BFL).
    front_principal_mm, rear_principal_mm : float
        Front principal plane from the first vertex; rear from the last vertex.
    front_nodal_mm, rear_nodal_mm : float
        Nodal points, same references (they equal the principal points in air).
    entrance_pupil, exit_pupil : Pupil
        Images of the stop in object and image space.
    pupil_magnification : float
        ``m_p = D_exit / D_entrance``.
    f_number : float
        ``EFL / D_entrance`` at the current stop setting (object at infinity).
    f_number_wide_open : float
        The same with the stop at its full diameter.
    axial_clear_f_number : float
        f-number with the axial beam limited by every clear aperture, not only the
        stop (equal to ``f_number`` unless another surface clips the axial beam).
    limiting_surface : int
        1-based surface that limits the axial beam (the stop unless clipped).
    stop_semi_diameter_mm : float
        Stop radius at the current setting.
    working_f_number : float
        ``1 / (2 |u'|)`` of the marginal ray from the focused axial object point.
    focus_mm : float
        Object distance from the image plane (``inf`` for infinity).
    film_distance_mm : float
        Last vertex to the image plane at this focus.
    total_track_mm : float
        First vertex to the image plane.
    lens_length_mm : float
        First to last vertex.
    magnification : float
        Lateral magnification at the focus (negative: inverted; 0 at infinity).
    f_eq_mm : float
        Pinhole-equivalent focal length at the focus: image height per unit tangent
        of the field angle seen from the entrance pupil; ``EFL (1 + |m| / m_p)``.
    lagrange_invariant : float
        ``n (u_m y_c - u_c y_m)`` of the marginal and unit-slope chief ray, mm·rad.
    """

    name: str
    wavelength_nm: float
    efl_mm: float
    bfl_mm: float
    ffl_mm: float
    front_principal_mm: float
    rear_principal_mm: float
    front_nodal_mm: float
    rear_nodal_mm: float
    entrance_pupil: Pupil
    exit_pupil: Pupil
    pupil_magnification: float
    f_number: float
    f_number_wide_open: float
    axial_clear_f_number: float
    limiting_surface: int
    stop_semi_diameter_mm: float
    working_f_number: float
    focus_mm: float
    film_distance_mm: float
    total_track_mm: float
    lens_length_mm: float
    magnification: float
    f_eq_mm: float
    lagrange_invariant: float

    # -- positions in the lens frame (z from the first vertex) --------------------
    @property
    def image_plane_z_mm(self) -> float:
        """Image (sensor) plane, from the first vertex."""
        return self.total_track_mm

    @property
    def entrance_pupil_z_mm(self) -> float:
        """Entrance pupil from the first vertex."""
        return self.entrance_pupil.z_mm

    @property
    def exit_pupil_z_mm(self) -> float:
        """Exit pupil from the first vertex."""
        return self.lens_length_mm + self.exit_pupil.z_mm

    @property
    def front_principal_z_mm(self) -> float:
        """Front principal plane H from the first vertex."""
        return self.front_principal_mm

    @property
    def rear_principal_z_mm(self) -> float:
        """Rear principal plane H' from the first vertex."""
        return self.lens_length_mm + self.rear_principal_mm

    @property
    def object_z_mm(self) -> float:
        """Focused object plane from the first vertex (``-inf`` at infinity)."""
        return self.total_track_mm - self.focus_mm


def unit_focus_image_distance_mm(efl_mm: float, span_mm: float) -> float:
    """Image conjugate ``b`` of a lens of focal length ``f`` with ``a + b = span``.

    The conjugates obey ``a + b = span`` and ``a b = f span``; ``b`` is the smaller
    root, ``b = (span - sqrt(span² - 4 f span)) / 2``. That form subtracts two
    nearly equal numbers when the object is far (at ``span = 1e10`` mm it loses
    about 1e-6 mm, four times Newton's shift ``f² / a`` of a 50 mm lens, and at
    ``span > 1e154`` mm ``span²`` overflows); the same root written as
    ``b = 2 f / (1 + sqrt(1 - 4 f / span))`` has no cancellation at any distance,
    tends to ``f + f² / span`` (Newton) and to ``f`` at ``span = inf``.

    Parameters
    ----------
    efl_mm : float
        Focal length ``f``, mm (> 0).
    span_mm : float
        ``a + b``: object-to-image distance less the principal-plane separation,
        mm, >= ``4 f`` (``inf`` allowed). Values rounded a hair below ``4 f``
        give the 1:1 conjugate ``2 f``.

    Returns
    -------
    float
        ``b``, rear principal plane to image, mm.
    """
    ratio = 4.0 * efl_mm / span_mm
    return 2.0 * efl_mm / (1.0 + math.sqrt(max(1.0 - ratio, 0.0)))


@dataclass(frozen=True, eq=False)
class _BaseRays:
    """The base rays ``a`` (y = 1, u = 0) and ``b`` (y = 0, u = 1) in float64.

    Attributes
    ----------
    ya, yb : ndarray of shape (N,)
        Heights of ``a`` and ``b`` at each vertex, mm.
    ua, ub : ndarray of shape (N,)
        Slopes of ``a`` and ``b`` after each surface.
    n_object : numpy scalar
        Index after the first surface, in the trace's precision.
    last : int
        0-based index of the last surface.
    """

    ya: np.ndarray
    yb: np.ndarray
    ua: np.ndarray
    ub: np.ndarray
    n_object: np.floating
    last: int


@dataclass(frozen=True)
class _Cardinal:
    """Focal lengths and principal planes (positions from the first vertex, mm)."""

    efl_mm: float
    bfl_mm: float
    ffl_mm: float
    front_principal_z_mm: float
    rear_principal_z_mm: float
    lens_length_mm: float


@dataclass(frozen=True, eq=False)
class _Pupils:
    """Stop setting, pupils and the unit-slope chief ray.

    Attributes
    ----------
    entrance_z_mm, entrance_diameter_mm : float
        Entrance pupil from the first vertex, and its diameter at the setting.
    exit_z_mm, exit_diameter_mm : float
        Exit pupil from the last vertex (``inf`` when the chief ray leaves parallel).
    magnification : float
        ``D_exit / D_entrance``.
    stop_semi_diameter_mm : float
        Stop radius at the setting.
    f_number, f_number_wide_open : float
        ``EFL / D_entrance`` at the setting and wide open.
    yc, uc : ndarray of shape (N,)
        Chief ray (object-space slope 1 through the entrance pupil centre).
    """

    entrance_z_mm: float
    entrance_diameter_mm: float
    exit_z_mm: float
    exit_diameter_mm: float
    magnification: float
    stop_semi_diameter_mm: float
    f_number: float
    f_number_wide_open: float
    yc: np.ndarray
    uc: np.ndarray


@dataclass(frozen=True)
class _Conjugates:
    """Object and image conjugates of unit focusing (``a`` is ``inf`` at infinity).

    Attributes
    ----------
    object_mm : float
        Front principal plane to the object, ``a``.
    image_mm : float
        Rear principal plane to the image, ``b``.
    magnification : float
        ``-b / a`` (0 at infinity).
    image_z_mm : float
        Image plane from the first vertex.
    film_distance_mm : float
        Image plane from the last vertex.
    """

    object_mm: float
    image_mm: float
    magnification: float
    image_z_mm: float
    film_distance_mm: float


def _settings(
    p: Prescription,
    wavelength_nm: float | None,
    focus_mm: float | None,
    f_number: float | None,
) -> tuple[float, float, float | None]:
    """Return the wavelength, focus and f-number asked for, the lens file's by default.

    Raises
    ------
    FocusError
        A wavelength or focus distance that is not positive.
    """
    lam = p.reference_wavelength_nm if wavelength_nm is None else float(wavelength_nm)
    focus = p.focus_mm if focus_mm is None else float(focus_mm)
    setting = p.f_number if f_number is None else f_number
    if not lam > 0:
        raise FocusError(f"wavelength must be > 0 nm, got {lam}")
    if not focus > 0:
        raise FocusError(f"focus distance must be > 0 mm (or inf), got {focus}")
    return lam, focus, setting


def _base_rays(p: Prescription, lam: float, dtype: np.dtype | type) -> _BaseRays:
    """Trace the base rays ``a`` and ``b`` at ``lam`` nm in ``dtype``; return them in float64."""
    rays = trace_paraxial(
        p, np.array([1.0, 0.0]), np.array([0.0, 1.0]), wavelength_nm=lam, dtype=dtype
    )
    f64 = np.float64
    ya, yb = rays.y_mm[:, 0].astype(f64), rays.y_mm[:, 1].astype(f64)
    ua, ub = rays.u_after[:, 0].astype(f64), rays.u_after[:, 1].astype(f64)
    return _BaseRays(ya, yb, ua, ub, rays.n_after[0], len(p.surfaces) - 1)


def _cardinal_points(
    p: Prescription, rays: _BaseRays, lam: float, dtype: np.dtype | type
) -> _Cardinal:
    """Return the focal lengths and principal planes from the base ray ``a``.

    The front focal point comes from the lens turned around.

    Raises
    ------
    FocusError
        The lens has no positive power.
    """
    ya, ua, last = rays.ya, rays.ua, rays.last
    if ua[last] >= 0:
        raise FocusError(
            f"{p.name}: the lens has no positive power at {lam:g} nm "
            f"(exit slope {ua[last]:.3g} for a unit-height parallel ray); it forms no real image"
        )
    efl = -1.0 / ua[last]
    bfl = -ya[last] / ua[last]
    length = p.lens_length_mm

    # Front focal point from the lens turned around
    rev = trace_paraxial(
        p.reversed(), np.array([1.0]), np.array([0.0]), wavelength_nm=lam, dtype=dtype
    )
    ffl = float(-rev.y_mm[-1, 0] / rev.u_after[-1, 0])
    z_front_focal = -ffl
    z_front_principal = z_front_focal + efl
    z_rear_focal = length + bfl
    z_rear_principal = z_rear_focal - efl
    return _Cardinal(efl, bfl, ffl, z_front_principal, z_rear_principal, length)


def _stop_semi_diameter(
    p: Prescription, setting: float | None, efl: float, n_wide: float, ya_stop: float
) -> float:
    """Return the stop radius, mm, that gives the f-number ``setting`` at infinity.

    ``None`` is wide open; an f-number slower than the stop allows narrows it, one
    within :data:`MARKED_F_NUMBER_SLACK` below wide open means wide open.

    Raises
    ------
    FocusError
        An f-number that is not positive or is faster than wide open.
    """
    stop_max = p.surfaces[p.stop_index].semi_diameter_mm
    if setting is None:
        return stop_max
    if not setting > 0:
        raise FocusError(f"f-number must be > 0, got {setting}")
    # a marked f-number within MARKED_F_NUMBER_SLACK below the wide-open value is
    # wide open: the marked series rounds powers of sqrt 2 (f/2.8 is 2.83)
    if setting < n_wide * (1 - MARKED_F_NUMBER_SLACK):
        raise FocusError(
            f"{p.name}: f/{setting:g} is faster than the lens's wide-open "
            f"f/{n_wide:.4g} (stop diameter {2 * stop_max:g} mm); choose f/{n_wide:.3g} or slower"
        )
    return min(stop_max, efl / max(setting, n_wide) / 2.0 * abs(ya_stop))


def _pupils(p: Prescription, rays: _BaseRays, efl: float, setting: float | None) -> _Pupils:
    """Find the stop's images, the stop setting of ``setting`` and the chief ray.

    Raises
    ------
    FocusError
        The stop is imaged to infinity, or the f-number cannot be set.
    """
    ya, yb, ua, ub, last = rays.ya, rays.yb, rays.ua, rays.ub, rays.last
    s = p.stop_index
    # Entrance pupil: the chief ray `b - (yb_s / ya_s) a` crosses the axis at the stop
    if ya[s] == 0:
        raise FocusError(f"{p.name}: the stop is imaged to infinity in object space")
    k_chief = yb[s] / ya[s]
    z_ep = k_chief
    stop_max = p.surfaces[s].semi_diameter_mm
    epd_wide = 2.0 * stop_max / abs(ya[s])
    n_wide = efl / epd_wide
    stop_semi = _stop_semi_diameter(p, setting, efl, n_wide, ya[s])
    epd = 2.0 * stop_semi / abs(ya[s])
    n_inf = efl / epd

    # Chief ray (object-space slope 1 through the entrance pupil centre)
    yc = yb - k_chief * ya
    uc = ub - k_chief * ua
    if uc[last] == 0:
        z_xp, xpd = math.inf, math.inf
    else:
        z_xp = -yc[last] / uc[last]
        h_marg = epd / 2.0
        xpd = 2.0 * abs(h_marg * (ya[last] + ua[last] * z_xp))
    m_p = xpd / epd
    return _Pupils(z_ep, epd, z_xp, xpd, m_p, stop_semi, n_inf, n_wide, yc, uc)


def _unit_focus(name: str, card: _Cardinal, focus: float) -> _Conjugates:
    """Focus by moving the whole lens: conjugates ``a + b = D - HH'``, ``a b = f (a + b)``.

    Raises
    ------
    FocusError
        ``focus`` is closer than the 1:1 conjugates.
    """
    efl = card.efl_mm
    z_front_principal, z_rear_principal = card.front_principal_z_mm, card.rear_principal_z_mm
    hh = z_rear_principal - z_front_principal
    if math.isinf(focus):
        a_dist, b_dist, m = math.inf, efl, 0.0
    else:
        span = focus - hh
        # (4f + HH') - HH' may round below 4f: exact 1:1 is allowed to 1e-12
        if span < 4.0 * efl * (1.0 - 1e-12):
            raise FocusError(
                f"{name}: focus {focus:g} mm is closer than the lens can focus; the "
                f"nearest object-to-image distance is {4 * efl + hh:.4g} mm (1:1)"
            )
        b_dist = unit_focus_image_distance_mm(efl, span)
        a_dist = span - b_dist
        m = -b_dist / a_dist
    z_image = z_rear_principal + b_dist
    film = z_image - card.lens_length_mm
    return _Conjugates(a_dist, b_dist, m, z_image, film)


def _marginal_ray(
    p: Prescription,
    rays: _BaseRays,
    pupils: _Pupils,
    card: _Cardinal,
    conj: _Conjugates,
    focus: float,
) -> tuple[np.ndarray, np.ndarray, float]:
    """Return the marginal ray ``(y, u)`` from the axial object point and the working f-number.

    The ray passes the stop rim; at infinity it is the base ray ``a`` scaled to the
    entrance pupil's radius.
    """
    ya, yb, ua, ub, last = rays.ya, rays.yb, rays.ua, rays.ub, rays.last
    s = p.stop_index
    epd = pupils.entrance_diameter_mm
    if math.isinf(focus):
        ym, um = ya * (epd / 2.0), ua * (epd / 2.0)
    else:
        z_obj = card.front_principal_z_mm - conj.object_mm
        # ray y(z) = u (z - z_obj) in object space: y0 = -u z_obj, u0 = u; the
        # products with a far object's huge -z_obj round by a relative 1e-16 only,
        # and the scale cancels in the normalisation to the stop rim
        ym_unit, um_unit = -z_obj * ya + yb, -z_obj * ua + ub
        u_obj_m = pupils.stop_semi_diameter_mm / abs(ym_unit[s])
        ym, um = ym_unit * u_obj_m, um_unit * u_obj_m
    working = 1.0 / (2.0 * abs(um[last])) if um[last] != 0 else math.inf
    return ym, um, working


def _axial_clear_f_number(p: Prescription, ym: np.ndarray, n_inf: float) -> tuple[float, int]:
    """Return the f-number with every clear aperture on the axial beam, and the 1-based limiting surface.

    A surface whose clear radius is below the marginal ray's height clips the beam
    (ratio above 1); otherwise the stop limits it.
    """
    s = p.stop_index
    ratios = np.array([abs(ym[k]) / q.semi_diameter_mm for k, q in enumerate(p.surfaces)])
    ratios[s] = 0.0
    limiting = int(np.argmax(ratios))
    clip = max(1.0, float(ratios[limiting]))
    axial_clear = n_inf * clip
    return axial_clear, (limiting if clip > 1.0 else s) + 1


def paraxial_analysis(
    prescription: Prescription,
    *,
    wavelength_nm: float | None = None,
    focus_mm: float | None = None,
    f_number: float | None = None,
    dtype: np.dtype | type = np.float64,
) -> ParaxialData:
    """Compute the first-order properties of a lens.

    Parameters
    ----------
    prescription : Prescription
    wavelength_nm : float, optional
        Default: the prescription's reference wavelength.
    focus_mm : float, optional
        Object distance measured from the image plane, as a focus scale reads; the
        whole lens moves to focus (unit focusing). ``inf`` (default: the lens
        file's default, else infinity) focuses at infinity.
    f_number : float, optional
        f-number setting at infinity; narrows the stop. Default: the lens file's
        default, else wide open.
    dtype : numpy dtype
        Arithmetic precision, float64 (reference) or float32.

    Returns
    -------
    ParaxialData

    Raises
    ------
    FocusError
        A focus closer than the lens can reach, an f-number faster than wide open,
        or a lens without positive power.
    """
    p = prescription
    lam, focus, setting = _settings(p, wavelength_nm, focus_mm, f_number)
    rays = _base_rays(p, lam, dtype)
    card = _cardinal_points(p, rays, lam, dtype)
    pupils = _pupils(p, rays, card.efl_mm, setting)
    conj = _unit_focus(p.name, card, focus)
    ym, um, working = _marginal_ray(p, rays, pupils, card, conj, focus)
    axial_clear, limiting_surface = _axial_clear_f_number(p, ym, pupils.f_number)
    # Pinhole-equivalent focal length: chief-ray image height per unit object slope
    # (a ray rising toward the lens comes from below the axis and images above it)
    yc, uc, last = pupils.yc, pupils.uc, rays.last
    f_eq = float(yc[last] + uc[last] * conj.film_distance_mm)
    lagrange = float((um[0] * yc[0] - uc[0] * ym[0]) * rays.n_object)
    length = card.lens_length_mm
    return ParaxialData(
        name=p.name,
        wavelength_nm=lam,
        efl_mm=float(card.efl_mm),
        bfl_mm=float(card.bfl_mm),
        ffl_mm=card.ffl_mm,
        front_principal_mm=float(card.front_principal_z_mm),
        rear_principal_mm=float(card.rear_principal_z_mm - length),
        front_nodal_mm=float(card.front_principal_z_mm),
        rear_nodal_mm=float(card.rear_principal_z_mm - length),
        entrance_pupil=Pupil(float(pupils.entrance_z_mm), float(pupils.entrance_diameter_mm)),
        exit_pupil=Pupil(float(pupils.exit_z_mm), float(pupils.exit_diameter_mm)),
        pupil_magnification=float(pupils.magnification),
        f_number=float(pupils.f_number),
        f_number_wide_open=float(pupils.f_number_wide_open),
        axial_clear_f_number=float(axial_clear),
        limiting_surface=limiting_surface,
        stop_semi_diameter_mm=float(pupils.stop_semi_diameter_mm),
        working_f_number=float(working),
        focus_mm=focus,
        film_distance_mm=float(conj.film_distance_mm),
        total_track_mm=float(conj.image_z_mm),
        lens_length_mm=float(length),
        magnification=float(conj.magnification),
        f_eq_mm=f_eq,
        lagrange_invariant=lagrange,
    )
