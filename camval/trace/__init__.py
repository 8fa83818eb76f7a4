"""Real rays: the sequential tracer, chief rays and the analyses built on them."""

from __future__ import annotations

from camval.trace.analysis import (
    DistortionCurve,
    FieldError,
    RelativeIllumination,
    distortion_curve,
    full_field_rad,
    pupil_irradiance,
    relative_illumination,
)
from camval.trace.chief import ChiefRays, trace_chief_rays
from camval.trace.system import OpticalSystem, from_paraxial, optical_system
from camval.trace.tracer import (
    ALIVE,
    CLIPPED,
    MISSED,
    TIR,
    LensGeometry,
    TraceError,
    TraceResult,
    lens_geometry,
    trace_rays,
)

__all__ = [
    "ALIVE",
    "CLIPPED",
    "MISSED",
    "TIR",
    "ChiefRays",
    "DistortionCurve",
    "FieldError",
    "LensGeometry",
    "OpticalSystem",
    "RelativeIllumination",
    "TraceError",
    "TraceResult",
    "distortion_curve",
    "from_paraxial",
    "full_field_rad",
    "lens_geometry",
    "optical_system",
    "pupil_irradiance",
    "relative_illumination",
    "trace_chief_rays",
    "trace_rays",
]
