"""What the subcommands share: the bundled default profile, JSON output, metric labels, and the
one error path of every command (:func:`one_line_errors`)."""
from __future__ import annotations

import errno
import json
import sys
from pathlib import Path

METRIC_LABELS = (('mae', 'MAE', '°C'), ('medae', 'MedAE', '°C'), ('mse', 'MSE', '°C²'),
                 ('rmse', 'RMSE', '°C'), ('bias', 'Bias', '°C'), ('sd', 'SD', '°C'),
                 ('r2', 'R²', ''))

EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130

# what to do about an OSError, by errno (the path and the system's reason come first)
_OS_HINTS = {
    errno.EACCES: 'choose a path you may write, or fix its permissions',
    errno.EPERM: 'choose a path you may write, or fix its permissions',
    errno.EROFS: 'the file system is read-only: choose another path',
    errno.ENOENT: 'check the path',
    errno.ENOTDIR: 'a file stands where a directory is needed: choose another path',
    errno.EISDIR: 'that is a directory: name a file',
    errno.EEXIST: 'it exists already: choose a new path',
    errno.ENOSPC: 'the device is full: free space or choose another path',
}


def describe_os_error(exc: OSError) -> str:
    """One line for an OSError: the path(s), the system's reason and what to do."""
    reason = exc.strerror or str(exc)
    path = exc.filename if exc.filename is not None else ''
    if exc.filename2 is not None:
        path = f'{path} -> {exc.filename2}'
    hint = _OS_HINTS.get(exc.errno, '')
    head = f'{path}: {reason}' if path else reason
    return f'{head} ({hint})' if hint else head


def error_line(exc: BaseException) -> str | None:
    """The one-line message of an operator-side error, None for a bug (which keeps its
    traceback). Checked by class name where the class lives in rclpy, so the CLI does not import
    rclpy for this."""
    from ..core.errors import PeltierChamberError
    if isinstance(exc, PeltierChamberError):
        return str(exc)
    if isinstance(exc, ConnectionError) or (isinstance(exc, OSError) and (
            exc.errno is not None or exc.filename is not None)):
        return describe_os_error(exc)      # not io.UnsupportedOperation & co: bugs
    name = type(exc).__name__
    if name == 'RCLError':          # rcl: a malformed params file, bad --ros-args
        return 'ROS arguments refused by rcl: ' + _first_line(str(exc))
    if name in ('InvalidParameterValueException', 'InvalidParameterTypeException',
                'ParameterNotDeclaredException', 'ParameterAlreadyDeclaredException'):
        return _first_line(str(exc))
    return None


def _first_line(text: str) -> str:
    lines = [ln.strip() for ln in text.strip().splitlines() if ln.strip()]
    return lines[0] if lines else text


def one_line_errors(prog: str, func, *args) -> int:
    """Run ``func(*args)``; an operator-side error prints ``prog: error: ...`` (one line) and
    returns 2, Ctrl-C prints ``prog: interrupted`` and returns 130. Anything else is a bug and
    keeps its traceback."""
    try:
        return func(*args)
    except KeyboardInterrupt:
        print(f'{prog}: interrupted', file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as exc:
        line = error_line(exc)
        if line is None:
            raise
        print(f'{prog}: error: {line}', file=sys.stderr)
        return EXIT_BAD_INPUT


def default_profile() -> Path:
    from ..core.config import config_dir
    return config_dir() / 'profiles' / 'cold_chain_24h.csv'


def write_json(obj, target) -> None:
    """Print ``obj`` as JSON (``target`` None or ``-``) or write it to the file ``target``:
    strict JSON, a non-finite number written ``null`` (:func:`~..core.arrays.jsonable`)."""
    from ..core.arrays import jsonable
    text = json.dumps(jsonable(obj), indent=2, sort_keys=False, allow_nan=False)
    if target in (None, '-'):
        print(text)
    else:
        Path(target).write_text(text + '\n')
