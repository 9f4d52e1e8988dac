"""Scalar-or-batch helpers: the control and plant classes run one scenario with Python floats
(the nodes, the offline engine) or a batch of scenarios with numpy arrays of shape (B,) as the
very same code (``engine.simulate_batch``). The few data-dependent choices go through these
helpers, which keep the float path as cheap as an inline conditional.

In such code a state is advanced as ``x = x + dx``, never ``x += dx``: on an array ``+=``
writes in place, into every other state that still refers to the same array.
"""
from __future__ import annotations

import math

import numpy as np


def is_batch(x) -> bool:
    return isinstance(x, np.ndarray)


def clip(x, lo, hi):
    if isinstance(x, float):        # also numpy's float64 scalars
        return lo if x < lo else hi if x > hi else x
    return np.clip(x, lo, hi)


def where(cond, a, b):
    """``a`` where ``cond`` else ``b`` (a Python conditional for a bool)."""
    if cond.__class__ is bool or cond.__class__ is np.bool_:
        return a if cond else b
    return np.where(cond, a, b)


def positive_part(x):
    """max(x, 0)."""
    if isinstance(x, float):
        return x if x > 0.0 else 0.0
    return np.maximum(x, 0.0)


def negative_part(x):
    """min(x, 0)."""
    if isinstance(x, float):
        return x if x < 0.0 else 0.0
    return np.minimum(x, 0.0)


def all_finite(x) -> bool:
    if isinstance(x, (float, int)):
        return math.isfinite(x)
    return bool(np.all(np.isfinite(x)))


def any_true(mask) -> bool:
    if mask.__class__ is bool or mask.__class__ is np.bool_:
        return bool(mask)
    return bool(np.any(mask))


def round_to(x, step: float):
    """x rounded to a multiple of ``step`` (half to even, as Python's round)."""
    if isinstance(x, float):
        return round(x / step) * step
    return np.round(x / step) * step


def exp(x):
    return math.exp(x) if isinstance(x, float) else np.exp(x)


def log(x):
    return math.log(x) if isinstance(x, float) else np.log(x)


def finite(x):
    """A bool, or a boolean array for a batch."""
    return math.isfinite(x) if isinstance(x, (float, int)) else np.isfinite(x)


def jsonable(v):
    """``v`` (dicts, lists, tuples, numpy scalars) with every non-finite number as None: strict
    JSON (``json.dumps(..., allow_nan=False)``) has no NaN or Infinity, and a metric that has
    no value (the R² of a flat reference) is written ``null``."""
    if isinstance(v, dict):
        return {k: jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [jsonable(x) for x in v]
    if isinstance(v, (np.floating, float)):
        return float(v) if math.isfinite(v) else None
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.bool_):
        return bool(v)
    return v
