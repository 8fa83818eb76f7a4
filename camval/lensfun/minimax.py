"""The linear minimax fit the lensfun export uses (distortion and vignetting)."""

from __future__ import annotations

import numpy as np

__all__ = ["minimax_coefficients"]


def minimax_coefficients(m: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Coefficients ``q`` of the least largest ``|m q - y|`` (a linear programme).

    Falls back to least squares where the programme fails.

    Parameters
    ----------
    m : ndarray of shape (N, K)
        The model's columns.
    y : ndarray of shape (N,)
        The values to fit.

    Returns
    -------
    ndarray of shape (K,)
    """
    from scipy.optimize import linprog

    n = m.shape[1]
    ones = np.ones((len(y), 1))
    a_ub = np.vstack([np.hstack([m, -ones]), np.hstack([-m, -ones])])
    b_ub = np.concatenate([y, -y])
    cost = np.zeros(n + 1)
    cost[-1] = 1.0
    r = linprog(cost, A_ub=a_ub, b_ub=b_ub, bounds=[(None, None)] * (n + 1), method="highs")
    if r.status == 0:
        return np.asarray(r.x[:n])
    q, *_ = np.linalg.lstsq(m, y, rcond=None)
    return q
