"""camval: validate camera models against real lens designs."""

from __future__ import annotations

__version__ = "0.1.0"

from camval.errors import CamvalError
from camval.optics import load_lens, paraxial_analysis

__all__ = [
    "CamvalError",
    "__version__",
    "check_model",
    "compare_real",
    "load_lens",
    "paraxial_analysis",
    "validate",
]


def __getattr__(name: str) -> object:
    """Import the validation entry points on first use (they pull in OpenCV)."""
    if name in ("validate", "check_model", "compare_real"):
        import camval.validate as v

        return v if name == "validate" else getattr(v, name)
    raise AttributeError(f"module 'camval' has no attribute {name!r}")
