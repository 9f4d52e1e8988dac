"""Measurement models: seeded Gaussian noise, fixed offset and resolution (quantisation).

Defaults: chamber air as an SHTC3 (0.1 degC repeatability, 0.01 degC resolution); module face as
an NTC through the ESP32's 12-bit ADC (0.25 degC noise, ~0.05 degC steps near ambient).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import require


@dataclass(frozen=True)
class SensorParams:
    noise_sd_c: float = 0.0
    resolution_c: float = 0.0
    offset_c: float = 0.0

    def __post_init__(self) -> None:
        for name in ('noise_sd_c', 'resolution_c'):
            v = getattr(self, name)
            require(math.isfinite(v) and v >= 0, 'SensorParams', name, v, 'a finite number >= 0')
        require(math.isfinite(self.offset_c), 'SensorParams', 'offset_c', self.offset_c, 'finite')


AIR_SHTC3 = SensorParams(noise_sd_c=0.1, resolution_c=0.01)
FACE_NTC = SensorParams(noise_sd_c=0.25, resolution_c=0.05)


class Sensor:
    """One sensor: ``measure(true_c)`` gives the reading; every random draw from its own seed."""

    def __init__(self, params: SensorParams, seed: int) -> None:
        self.params = params
        self._rng = np.random.default_rng(seed)
        # draw noise in blocks: one Python call per sample stays cheap
        self._block = np.empty(0)
        self._i = 0

    def measure(self, true_c: float) -> float:
        p = self.params
        y = true_c + p.offset_c
        if p.noise_sd_c:
            if self._i >= self._block.size:
                self._block = self._rng.standard_normal(4096) * p.noise_sd_c
                self._i = 0
            y += float(self._block[self._i])
            self._i += 1
        if p.resolution_c:
            y = round(y / p.resolution_c) * p.resolution_c
        return y
