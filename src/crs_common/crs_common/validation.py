"""Input checks shared by the project's core modules: errors that say what was expected and what came.

Every package raises its own ``ValueError`` subclass; these helpers take that class as an argument so
that the message format is the same everywhere (as spatialmath's ``argcheck``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

#: numpy's float64 descriptor (a singleton): ``a.dtype is FLOAT64`` is the hot paths' quick test (a fraction of the
#: cost of ``a.dtype == np.float64``); it is conservative: an equal but distinct descriptor (an unpickled array)
#: fails it and takes the full checks.
FLOAT64 = np.dtype(np.float64)


class CrsValueError(ValueError):
    """Base of every invalid-input error raised by the project's core modules."""


def as_float_array(
    value: ArrayLike,
    shape: Sequence[int | None],
    name: str,
    error: type[ValueError] = CrsValueError,
    *,
    allow_nan: bool = False,
) -> FloatArray:
    """Return ``value`` as a float64 array of ``shape`` (``None`` = any length), or raise ``error``.

    The message names the argument, the expected shape and what was received; non-finite values are
    rejected unless ``allow_nan`` (then NaN is allowed but infinity is not).
    """
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise error(f"{name}: expected a numeric array of shape {_fmt(shape)}, got {value!r:.80}") from exc
    if arr.ndim != len(shape) or any(s is not None and s != n for s, n in zip(shape, arr.shape, strict=True)):
        raise error(f"{name}: expected shape {_fmt(shape)}, got {arr.shape}")
    if allow_nan:
        if np.isinf(arr).any():
            raise error(f"{name}: expected finite values or NaN, got infinity at {_where(np.isinf(arr))}")
    elif not np.isfinite(arr).all():
        raise error(f"{name}: expected finite values, got NaN or infinity at {_where(~np.isfinite(arr))}")
    return arr


def _fmt(shape: Sequence[int | None]) -> str:
    return "(" + ", ".join("N" if s is None else str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"


def _where(mask: NDArray[np.bool_]) -> str:
    idx = np.argwhere(mask)
    shown = ", ".join(str(tuple(int(i) for i in row)) for row in idx[:4])
    return f"index {shown}" + (f" and {len(idx) - 4} more" if len(idx) > 4 else "")
