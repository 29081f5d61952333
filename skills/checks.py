"""Checks of the values a user hands the skill library (arrays, numbers, flags), each refused with
the typed error the caller names and a message that says what was given and what to pass."""

from __future__ import annotations

import math

import numpy as np

from .errors import SkillError

_REAL_TYPES = (int, float, np.integer, np.floating)


def describe(value) -> str:
    """A short description of `value` for an error message: its type, and shape and dtype for arrays."""
    if isinstance(value, np.ndarray):
        return f"an array of shape {value.shape} and dtype {value.dtype}"
    text = repr(value)
    return f"{type(value).__name__} {text if len(text) <= 60 else text[:60] + '...'}"


def real_array(value, what: str, error=SkillError) -> np.ndarray:
    """`value` as a float64 array if it holds real numbers (booleans, integers or floats; not
    complex numbers, text, dates or Python objects), else `error`."""
    arr = value
    if not isinstance(arr, np.ndarray):
        try:
            arr = np.asarray(value)
        except (ValueError, TypeError, OverflowError, RecursionError):
            raise error(f"{what} is {describe(value)}, not an array of numbers (ragged or mixed); pass a "
                        "rectangular array of real numbers") from None
    kind = arr.dtype.kind
    if kind == "O" and all(isinstance(v, _REAL_TYPES) for v in arr.flat):
        try:
            return arr.astype(float)
        except OverflowError:
            raise error(f"{what} holds a number too large for a float; pass real numbers") from None
    if kind not in "biuf":
        raise error(f"{what} is {describe(arr)}; pass real numbers (not complex numbers, text or objects)")
    return arr.astype(float, copy=False)


def real_number(value, what: str, error=SkillError) -> float:
    """`value` as a float if it is one real number (a Python or NumPy int or float, or a 0-d array
    of one; not a bool, text or complex), else `error`. NaN and inf pass: check them where needed."""
    if isinstance(value, np.ndarray) and value.shape == () and value.dtype.kind in "iuf":
        value = value.item()
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, _REAL_TYPES):
        raise error(f"{what} is {describe(value)}; pass a real number")
    try:
        return float(value)
    except OverflowError:
        raise error(f"{what} = {value!r} is too large for a float; pass a real number") from None


def whole_number(value, what: str, error=SkillError, low: int | None = None, high: int | None = None,
                 hint: str = "") -> int:
    """`value` as an int if it is a whole number (a Python or NumPy integer, not a bool) in
    [low, high], else `error` (with `hint` after the value when given)."""
    if isinstance(value, np.ndarray) and value.shape == () and value.dtype.kind in "iu":
        value = value.item()
    ok = isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))
    if ok and (low is None or value >= low) and (high is None or value <= high):
        return int(value)
    if not hint:
        bounds = (f" in [{low}, {high}]" if high is not None else f" >= {low}") if low is not None else ""
        hint = f"pass a whole number{bounds}"
    raise error(f"{what} = {value!r}; {hint}" if ok or isinstance(value, (int, float, str, bool)) else
                f"{what} is {describe(value)}; {hint}")


def finite_number(value, what: str, error=SkillError, low: float | None = None, high: float | None = None,
                  low_open: bool = False, hint: str = "") -> float:
    """`value` as a finite float in [low, high] (``(low, high]`` with `low_open`), else `error`."""
    x = real_number(value, what, error)
    ok = math.isfinite(x) and (low is None or (x > low if low_open else x >= low)) and (high is None or x <= high)
    if not ok:
        if not hint:
            lo = "" if low is None else (f" > {low}" if low_open else f" >= {low}")
            hint = f"pass a finite number{lo}{'' if high is None else f' <= {high}'}"
        raise error(f"{what} = {value!r}; {hint}")
    return x


def flag(value, what: str, error=SkillError) -> bool:
    """`value` as a bool if it is True or False (Python or NumPy), else `error` (a text such as
    "no" or a number is not taken for one)."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    raise error(f"{what} = {value!r}; pass True or False" if isinstance(value, (int, float, str)) else
                f"{what} is {describe(value)}; pass True or False")
