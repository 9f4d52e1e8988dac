"""Loading the YAML parameter files of ``config/`` (ROS 2 params-file format).

The files keep the paper's units (minutes, 1/min) so they can be read against Tables 5, 6 and 8;
this module is the boundary where they become seconds (``docs/units.md``). Every error names the file
and the dotted key.
"""
from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any, Mapping

import yaml

from .control.cascade import GAINS, AirLoopParams, CascadeParams, FaceLoopParams, LoopTuning
from .errors import ConfigError
from .fopdt import FopdtModel

LOOPS = ('C_T', 'C_Dh', 'C_Dc')
MODELS = ('G_T', 'G_Dh', 'G_Dc')
_TUNING_KEYS = tuple(key for _, _, key, _ in GAINS)   # the paper's units (minutes)


def config_dir() -> Path:
    """``$PELTIER_CHAMBER_CONFIG``, else the source tree's ``config/``, else the ament share."""
    env = os.environ.get('PELTIER_CHAMBER_CONFIG')
    if env:
        return Path(env)
    source = Path(__file__).resolve().parents[2] / 'config'
    if (source / 'controllers.yaml').is_file():
        return source
    try:
        from ament_index_python.packages import get_package_share_directory
        return Path(get_package_share_directory('peltier_chamber')) / 'config'
    except Exception:  # noqa: BLE001 - no ament index: fall back to the source path
        return source


def read_params_file(path: str | os.PathLike) -> dict[str, Any]:
    """The ``ros__parameters`` mapping of a params file (first node entry, usually ``/**``)."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise ConfigError(f'{path}: cannot read: {exc.strerror}') from exc
    except yaml.YAMLError as exc:
        raise ConfigError(f'{path}: not valid YAML: {exc}') from exc
    if not isinstance(data, dict) or not data:
        raise ConfigError(f'{path}: expected a params file (node name -> ros__parameters)')
    node = next(iter(data.values()))
    if not isinstance(node, dict) or 'ros__parameters' not in node:
        raise ConfigError(f'{path}: missing key ros__parameters under {next(iter(data))!r}')
    params = node['ros__parameters']
    if not isinstance(params, dict):
        raise ConfigError(f'{path}: ros__parameters must be a mapping')
    return params


def _section(mapping: Mapping, key: str, path: Path, where: str) -> Any:
    if not isinstance(mapping, Mapping) or key not in mapping:
        raise ConfigError(f'{path}: missing key {where}{key}')
    return mapping[key]


def _number(mapping: Mapping, key: str, path: Path, where: str) -> float:
    value = _section(mapping, key, path, where)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f'{path}: {where}{key} = {value!r}: must be a finite number')
    return float(value)


def _check_keys(mapping: Mapping, allowed: tuple[str, ...], path: Path, where: str) -> None:
    unknown = sorted(set(mapping) - set(allowed))
    if unknown:
        raise ConfigError(f'{path}: {where}: unknown key(s) {unknown}; allowed: {list(allowed)}')


def _wrap(path: Path, where: str, build):
    try:
        return build()
    except ConfigError as exc:
        raise ConfigError(f'{path}: {where}: {exc}') from exc


def tuning_from_mapping(m: Mapping, path: Path, where: str) -> LoopTuning:
    """A :class:`LoopTuning` from the paper's units (T_i, T_d in min, K_b in 1/min)."""
    if not isinstance(m, Mapping):
        raise ConfigError(f'{path}: {where} must be a mapping of {list(_TUNING_KEYS)}')
    _check_keys(m, _TUNING_KEYS, path, where)
    v = {k: _number(m, k, path, where + '.') for k in _TUNING_KEYS}
    return _wrap(path, where, lambda: LoopTuning.from_unit(60.0, *(v[k] for k in _TUNING_KEYS)))


def load_models(path: str | os.PathLike | None = None) -> dict[str, FopdtModel]:
    """Table 5 models from ``models.yaml``: {'G_T', 'G_Dh', 'G_Dc'} -> FopdtModel (seconds)."""
    path = Path(path) if path else config_dir() / 'models.yaml'
    models = _section(read_params_file(path), 'models', path, '')
    out = {}
    for name in MODELS:
        m = _section(models, name, path, 'models.')
        where = f'models.{name}'
        _check_keys(m, ('gain', 'tau_min', 'dead_time_min'), path, where)
        g, t, d = (_number(m, k, path, where + '.') for k in ('gain', 'tau_min', 'dead_time_min'))
        out[name] = _wrap(path, where, lambda: FopdtModel.from_minutes(g, t, d))
    return out


def load_controller_sets(path: str | os.PathLike | None = None) -> dict[str, dict[str, LoopTuning]]:
    """Every named set of ``controllers.yaml``: name -> {'C_T', 'C_Dh', 'C_Dc'} -> LoopTuning."""
    path = Path(path) if path else config_dir() / 'controllers.yaml'
    sets = _section(read_params_file(path), 'sets', path, '')
    return {name: {loop: tuning_from_mapping(_section(loops, loop, path, f'sets.{name}.'), path,
                                             f'sets.{name}.{loop}') for loop in LOOPS}
            for name, loops in sets.items()}


def cascade_params(set_name: str | None = None, *, tunings: Mapping[str, LoopTuning] | None = None,
                   controllers_path=None, models_path=None,
                   models: Mapping[str, FopdtModel] | None = None, smith_predictor: bool = True,
                   **overrides) -> CascadeParams:
    """Full :class:`CascadeParams` for a named set (default: the file's ``controller_set``).

    ``tunings`` replaces the named set's gains; ``overrides`` replaces settings of the
    ``cascade`` section (``sample_time_s``, ``neutral_face_c``, ...); ``smith_predictor=False``
    gives the plain 2-DOF PID loops (the paper's Table 7 comparison of the tuning rules).
    """
    cpath = Path(controllers_path) if controllers_path else config_dir() / 'controllers.yaml'
    params = read_params_file(cpath)
    settings = dict(_section(params, 'cascade', cpath, ''))
    unknown = sorted(set(overrides) - set(settings))
    if unknown:
        raise ConfigError(f'cascade_params: unknown override(s) {unknown}; allowed: '
                          f'{sorted(settings)}')
    settings.update(overrides)
    s = {k: _number(settings, k, cpath, 'cascade.') for k in settings}
    if tunings is None:
        sets = load_controller_sets(cpath)
        name = set_name or params.get('controller_set', 'optimized')
        if name not in sets:
            raise ConfigError(f'{cpath}: unknown controller set {name!r}; available: '
                              f'{sorted(sets)}')
        tunings = sets[name]
    else:
        name = set_name or 'custom'
    models = models or load_models(models_path)
    dt = s['sample_time_s']
    air = _wrap(cpath, 'cascade', lambda: AirLoopParams(
        tunings['C_T'], models['G_T'], dt, s['face_min_c'], s['face_max_c'],
        s['max_measurement_age_s'], s['air_filter_s'], smith_predictor))
    face = _wrap(cpath, 'cascade', lambda: FaceLoopParams(
        tunings['C_Dh'], tunings['C_Dc'], models['G_Dh'], models['G_Dc'], dt, s['duty_max'],
        s['hysteresis_c'], s['min_dwell_s'], s['switch_filter_s'], s['neutral_face_c'],
        s['max_measurement_age_s'], smith_predictor))
    return CascadeParams(air, face, name)
