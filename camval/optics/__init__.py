"""Lens prescriptions, glass, paraxial optics and the thin/thick approximations."""

from __future__ import annotations

from camval.optics.approx import (
    DepthOfField,
    ThickLens,
    circle_of_confusion_mm,
    depth_of_field,
    thick_lens,
    thin_lens,
)
from camval.optics.glass import CATALOG, Material, lookup_glass, nearest_glass
from camval.optics.lensfile import dumps_lens, loads_lens, read_lens_toml, write_lens_toml
from camval.optics.library import list_lenses, load_lens, read_lens, resolve_lens_path
from camval.optics.paraxial import ParaxialData, Pupil, paraxial_analysis, trace_paraxial
from camval.optics.pbrt import read_pbrt_dat
from camval.optics.prescription import Prescription, SensorSpec, Surface, sag_mm
from camval.optics.zemax import read_zemax_zmx

__all__ = [
    "CATALOG",
    "DepthOfField",
    "Material",
    "ParaxialData",
    "Prescription",
    "Pupil",
    "SensorSpec",
    "Surface",
    "ThickLens",
    "circle_of_confusion_mm",
    "depth_of_field",
    "dumps_lens",
    "list_lenses",
    "load_lens",
    "loads_lens",
    "lookup_glass",
    "nearest_glass",
    "paraxial_analysis",
    "read_lens",
    "read_lens_toml",
    "read_pbrt_dat",
    "read_zemax_zmx",
    "resolve_lens_path",
    "sag_mm",
    "thick_lens",
    "thin_lens",
    "trace_paraxial",
    "write_lens_toml",
]
