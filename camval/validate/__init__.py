"""Validation: the lens model against the camera model.

``camval.validate(lens, ...)`` renders, calibrates and compares one lens
(:func:`camval.validate.run.validate`); ``camval.check_model(lens, claimed)`` holds a
claimed camera model against the prescription. This package is callable so that
``camval.validate(...)`` is the function while ``camval.validate.run`` and its
siblings stay importable.
"""

from __future__ import annotations

import sys
import types
from typing import Any

from camval.validate.run import LensValidation, check_model, compare_real
from camval.validate.run import validate as _validate

__all__ = ["LensValidation", "check_model", "compare_real"]


class _CallableModule(types.ModuleType):
    """A module whose call is :func:`camval.validate.run.validate`."""

    def __call__(self, *args: Any, **kwargs: Any) -> LensValidation:
        return _validate(*args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule
