"""The project's exceptions: one small module, each subclassing a built-in.

``ConfigError``, ``ProfileError`` and ``DataError`` are ``ValueError`` subclasses, so callers that
only know the standard library can still catch them.
"""
import math


class PeltierChamberError(Exception):
    """Base class of every error raised on purpose by peltier_chamber."""


class ConfigError(PeltierChamberError, ValueError):
    """A parameter or configuration value is invalid; the message names the field and value."""


class ProfileError(PeltierChamberError, ValueError):
    """A temperature profile is unusable; the message names the file, line and reason."""


class DataError(PeltierChamberError, ValueError):
    """Measured data cannot support the requested computation (identification, metrics)."""


def is_finite_number(x) -> bool:
    """True for a finite int or float (not a bool, not NaN or infinite): the one check of a
    configured number.

    >>> is_finite_number(2.5), is_finite_number(float('nan')), is_finite_number('1')
    (True, False, False)
    """
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def require(ok: bool, owner: str, field: str, value, allowed: str) -> None:
    """Raise :class:`ConfigError` naming ``owner.field``, its value and what is allowed.

    >>> require(True, 'PidParams', 'kp', 1.0, 'a finite number > 0')
    >>> require(False, 'PidParams', 'kp', -1.0, 'a finite number > 0')
    Traceback (most recent call last):
    ...
    peltier_chamber.core.errors.ConfigError: PidParams.kp = -1.0: must be a finite number > 0
    """
    if not ok:
        raise ConfigError(f'{owner}.{field} = {value!r}: must be {allowed}')
