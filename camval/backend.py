"""Array backends: the same kernels run on numpy or torch, chosen from the inputs.

There is no global switch. :func:`get_ops` looks at the arrays it is given (or an
explicit ``backend`` name) and returns the small set of element-wise operations
the kernels use. numpy float64 is the reference; torch runs on CPU or CUDA in
float32 or float64, with device and dtype taken from its inputs.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from camval.errors import CamvalError

__all__ = ["ArrayOps", "BackendError", "broadcast_inputs", "get_ops", "to_numpy"]


class BackendError(CamvalError, TypeError):
    """Arrays from different libraries, or a backend that is not installed."""


@dataclass(frozen=True)
class ArrayOps:
    """Element-wise operations of one array library.

    Attributes
    ----------
    name : {"numpy", "torch"}
    xp : module
        numpy or torch.
    """

    name: str
    xp: Any

    def asarray(self, a: Any, like: Any | None = None) -> Any:
        """Convert ``a`` to this backend, with the dtype and device of ``like``."""
        if self.name == "numpy":
            dtype = None if like is None else like.dtype
            return np.asarray(a, dtype=dtype)
        torch = self.xp
        if like is not None:
            return torch.as_tensor(a, dtype=like.dtype, device=like.device)
        return torch.as_tensor(a, dtype=torch.float64)

    def sqrt0(self, a: Any) -> Any:
        """Square root of ``max(a, 0)`` (never NaN)."""
        if self.name == "numpy":
            return np.sqrt(np.maximum(a, 0.0))
        return self.xp.sqrt(self.xp.clamp_min(a, 0.0))

    def where(self, cond: Any, a: Any, b: Any) -> Any:
        """Element-wise select."""
        return self.xp.where(cond, a, b)

    def copysign(self, a: Any, b: Any) -> Any:
        """Return ``|a|`` with the sign of ``b``."""
        return self.xp.copysign(a, b)

    def stack_last(self, parts: list[Any]) -> Any:
        """Stack arrays along a new trailing axis."""
        if self.name == "numpy":
            return np.stack(parts, axis=-1)
        return self.xp.stack(parts, dim=-1)

    def full_like(self, a: Any, value: Any, dtype: Any = None) -> Any:
        """Array of ``value`` with the shape (and device) of ``a``."""
        if dtype is None:
            return self.xp.full_like(a, value)
        return self.xp.full_like(a, value, dtype=dtype)

    def int8(self) -> Any:
        """Return the int8 dtype."""
        return self.xp.int8

    # -- the few operations whose names or keywords differ between the libraries --
    def cat_last(self, parts: list[Any]) -> Any:
        """Concatenate along the last axis."""
        if self.name == "numpy":
            return np.concatenate(parts, axis=-1)
        return self.xp.cat(parts, dim=-1)

    def norm_last(self, a: Any) -> Any:
        """Euclidean norm over the last axis, kept as a length-1 axis."""
        if self.name == "numpy":
            return np.linalg.norm(a, axis=-1, keepdims=True)
        return self.xp.linalg.vector_norm(a, dim=-1, keepdim=True)

    def mean_last(self, a: Any) -> Any:
        """Mean over the last axis."""
        return a.mean(axis=-1) if self.name == "numpy" else a.mean(dim=-1)

    def sum_last(self, a: Any) -> Any:
        """Sum over the last axis."""
        return a.sum(axis=-1) if self.name == "numpy" else a.sum(dim=-1)

    def clip(self, a: Any, lo: Any, hi: Any) -> Any:
        """Clip into [lo, hi]."""
        return np.clip(a, lo, hi) if self.name == "numpy" else self.xp.clamp(a, lo, hi)

    def full(self, shape: tuple[int, ...], value: float, like: Any) -> Any:
        """Array of ``value`` with the dtype and device of ``like``."""
        if self.name == "numpy":
            return np.full(shape, value, dtype=like.dtype)
        return self.xp.full(shape, value, dtype=like.dtype, device=like.device)

    def broadcast_to(self, a: Any, shape: tuple[int, ...]) -> Any:
        """Broadcast (a view)."""
        return self.xp.broadcast_to(a, shape)

    def searchsorted(self, table: Any, values: Any) -> Any:
        """Return the indices that insert ``values`` into the sorted ``table``."""
        return self.xp.searchsorted(table, values)

    def floor_int(self, a: Any) -> Any:
        """Floor, as integers (usable as indices)."""
        f = self.xp.floor(a)
        return f.astype(np.int64) if self.name == "numpy" else f.long()

    def to_backend(self, a: Any, like: Any) -> Any:
        """Convert a numpy array to this backend with the dtype and device of ``like``."""
        return self.asarray(a, like=like)


def _is_torch(a: Any) -> bool:
    return type(a).__module__.startswith("torch")


def get_ops(*arrays: Any, backend: str | None = None) -> ArrayOps:
    """Return the operations for the arrays' library (or the named backend).

    Raises
    ------
    BackendError
        If the arrays mix numpy and torch, or torch is requested but missing.
    """
    kinds = {"torch" if _is_torch(a) else "numpy" for a in arrays if a is not None}
    if backend is not None:
        kinds.add(backend)
    if len(kinds) > 1:
        raise BackendError(f"arrays from different libraries: {sorted(kinds)}; convert them first")
    name = kinds.pop() if kinds else "numpy"
    if name == "torch":
        try:
            import torch
        except ImportError:
            raise BackendError(
                "torch is not installed: pip install 'camval[torch]' (CPU: torch==2.13.0)"
            ) from None
        return ArrayOps("torch", torch)
    if name != "numpy":
        raise BackendError(f"unknown backend {name!r}; use 'numpy' or 'torch'")
    return ArrayOps("numpy", np)


def broadcast_inputs(*arrays: Any) -> tuple[ArrayOps, list[Any]]:
    """Return the arrays' operations and the arrays broadcast to one shape.

    numpy inputs (or array-likes) become float64 arrays; torch tensors stay as they
    are (dtype and device kept).
    """
    ops = get_ops(*arrays)
    if ops.name == "numpy":
        arrays = tuple(np.asarray(a, dtype=float) for a in arrays)
    shape = tuple(np.broadcast_shapes(*(tuple(a.shape) for a in arrays)))
    return ops, [ops.broadcast_to(a, shape) for a in arrays]


def to_numpy(a: Any) -> np.ndarray:
    """Return ``a`` as a numpy array (copying from a torch device if needed)."""
    if _is_torch(a):
        return a.detach().cpu().numpy()
    return np.asarray(a)
