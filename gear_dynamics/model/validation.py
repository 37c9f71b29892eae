"""The vocabulary of parameter validation: the error, the range checks, the field table.

Every parameter set of the package validates through these, so that a refused value reads the
same everywhere: the key, the value and the allowed range (``ParameterError``).
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any


class ParameterError(ValueError):
    """A parameter value outside its allowed range.

    Attributes
    ----------
    key : str
        The parameter key (as used by ``--set KEY=VALUE`` and the ROS parameters).
    value : object
        The offending value.
    allowed : str
        The allowed range, in words.
    """

    def __init__(self, key: str, value: Any, allowed: str) -> None:
        self.key = key
        self.value = value
        self.allowed = allowed
        super().__init__(f'{key} = {value!r} is not allowed: {allowed}')


def check_real(key: str, value: Any, *, lo: float | None = None, hi: float | None = None,
               lo_open: bool = False, hi_open: bool = False) -> float:
    """Return ``value`` as a float, or raise :class:`ParameterError` if it is out of range."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        try:
            import numpy as np
            if not isinstance(value, np.floating | np.integer):
                raise ParameterError(key, value, _allowed(lo, hi, lo_open, hi_open))
        except ImportError:  # pragma: no cover - numpy is a dependency
            raise ParameterError(key, value, _allowed(lo, hi, lo_open, hi_open)) from None
    v = float(value)
    # The message is built only for a refusal: a measured input (a rig's 2 000 a second) is
    # checked here on every sample.
    if not math.isfinite(v) or (lo is not None and (v < lo or (lo_open and v == lo))) or \
            (hi is not None and (v > hi or (hi_open and v == hi))):
        raise ParameterError(key, value, _allowed(lo, hi, lo_open, hi_open))
    return v


def _allowed(lo: float | None, hi: float | None, lo_open: bool, hi_open: bool) -> str:
    """What :func:`check_real` allows, in words (``a finite real number >= 0 and <= 1``)."""
    lo_s = '' if lo is None else f"{'>' if lo_open else '>='} {lo:g}"
    hi_s = '' if hi is None else f"{'<' if hi_open else '<='} {hi:g}"
    return 'a finite real number' + (' ' if lo_s or hi_s else '') + ' and '.join(
        s for s in (lo_s, hi_s) if s)


def check_series(key: str, value: Any, *, lo: float | None = None,
                 max_len: int = 32) -> tuple[float, ...]:
    """Return a harmonic series (amplitudes for r = 1, 2, ...) as a tuple of floats."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        value = (value,)
    try:
        items = tuple(value)
    except TypeError:
        raise ParameterError(key, value, 'a number or a sequence of numbers') from None
    if len(items) > max_len:
        raise ParameterError(key, value, f'at most {max_len} harmonics')
    return tuple(check_real(f'{key}[{i}]', v, lo=lo) for i, v in enumerate(items))


@dataclass(frozen=True)
class FieldSpec:
    """What a physical parameter means and which values it takes.

    One source for validation, documentation and the ROS parameter descriptors.

    Parameters
    ----------
    description : str
        What it is.
    unit : str
        SI unit.
    lo, hi : float or None
        Allowed range.
    lo_open : bool
        Whether ``lo`` itself is excluded.
    series : bool
        A harmonic series (a list, one value per harmonic r = 1, 2, ...).
    """

    description: str
    unit: str
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    series: bool = False

    def check(self, key: str, value: Any) -> float:
        """Validate a scalar value (ParameterError names key, value and range)."""
        return check_real(key, value, lo=self.lo, hi=self.hi, lo_open=self.lo_open)

