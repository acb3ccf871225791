"""Turning user input into the float64 arrays the core takes (shapes are checked in Rust)."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
"""A float64 numpy array (positions in m, angles in rad, probabilities)."""


def as_float_array(name: str, value: npt.ArrayLike) -> FloatArray:
    """A C-contiguous float64 array; TypeError for non-numeric input."""
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError) as exc:  # ragged nesting and the like
        raise ValueError(f"{name} must be a rectangular numeric array: {exc}") from None
    if arr.dtype.kind not in "iuf":
        raise TypeError(f"{name} must hold real numbers, got dtype {arr.dtype}")
    return np.ascontiguousarray(arr, dtype=np.float64)


def as_antennas(value: npt.ArrayLike | None) -> list[int] | None:
    if value is None:
        return None
    arr = np.asarray(value)
    if arr.ndim != 1 or (arr.size and arr.dtype.kind not in "iu"):
        raise TypeError(f"antennas must be a 1-D sequence of integer indices, got {value!r}")
    return [int(a) for a in arr]
