"""camval: validate camera models against real lens designs."""

from __future__ import annotations

__version__ = "0.1.0"

from camval.errors import CamvalError
from camval.optics import load_lens, paraxial_analysis

__all__ = ["CamvalError", "__version__", "load_lens", "paraxial_analysis"]
