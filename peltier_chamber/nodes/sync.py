"""Lockstep sample gate (pure Python, no rclpy): when may a loop compute sample k?

In simulation the plant advances only after the duty of the current sample arrived, so every
input of sample k eventually arrives, but over DDS in no guaranteed order across topics. A loop
therefore computes sample k (time t_k, from the trigger message's stamp) only when every
required input carries a stamp >= t_k - lag (lag 0: the same sample; lag dt: the previous one,
e.g. the inner loop's state). A late input is waited for as long as its node is there
(:meth:`SampleGate.must_compute`): after ``timeout_s`` of wall time the sample is computed with
the latest values when a late input has no publisher (its node is gone), and after
``stall_timeout_s`` when every late input still has one (its node hangs). A slow node, or a
loaded machine, therefore only slows the graph and never changes a result; a missing or hung
node degrades the loop (and shows in diagnostics), it never deadlocks the graph. An input
known never to come for a sample (:meth:`SampleGate.excuse`: plant_sim announced that it dropped
the reading its node needs) is not waited for at all.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass
class _Input:
    lag_s: float
    required: bool = True
    stamp_s: float = -math.inf
    value: object = None
    excused_s: float = -math.inf      # the sample whose value is known never to come


@dataclass
class SampleGate:
    """Collects the latest value and stamp of each input and decides when a sample is complete."""

    tolerance_s: float = 1e-6
    _inputs: dict = field(default_factory=dict)
    _pending: float | None = None
    _pending_since: float = 0.0

    def add_input(self, name: str, lag_s: float = 0.0, required: bool = True) -> None:
        self._inputs[name] = _Input(lag_s, required)

    def set_required(self, name: str, required: bool) -> None:
        self._inputs[name].required = required

    def update(self, name: str, stamp_s: float, value) -> None:
        inp = self._inputs[name]
        inp.stamp_s = stamp_s
        inp.value = value

    def excuse(self, name: str, stamp_s: float) -> None:
        """The input's value of sample ``stamp_s`` will not come (its node has nothing to
        compute for it: plant_sim dropped the reading it needs): the gate stops waiting for it,
        and the sample is computed with the latest value, as after a timeout. Its stamp and
        value are untouched (the value's age still counts)."""
        inp = self._inputs[name]
        inp.excused_s = max(inp.excused_s, stamp_s)

    def value(self, name: str):
        return self._inputs[name].value

    def stamp(self, name: str) -> float:
        return self._inputs[name].stamp_s

    def missing(self, t_s: float) -> list[str]:
        """Required inputs not yet at sample ``t_s``."""
        return [n for n, i in self._inputs.items()
                if i.required and max(i.stamp_s, i.excused_s) < t_s - i.lag_s - self.tolerance_s]

    def superseded(self, t_s: float) -> bool:
        """A required input of the same sample (lag 0) already carries a later sample's
        stamp: the value of sample ``t_s`` will never come (plant_sim went on without it, as
        after a dropped face reading), and a later one must not stand in for it."""
        return any(i.required and i.lag_s == 0 and i.stamp_s > t_s + self.tolerance_s
                   for i in self._inputs.values())

    def offer(self, t_s: float, now_wall_s: float) -> bool:
        """Sample ``t_s`` is wanted; True when it may be computed now."""
        if self._pending is None or t_s > self._pending:
            self._pending = t_s
            self._pending_since = now_wall_s
        return not self.missing(t_s)

    @property
    def pending(self) -> float | None:
        return self._pending

    def timed_out(self, now_wall_s: float, timeout_s: float) -> bool:
        return self._pending is not None and now_wall_s - self._pending_since >= timeout_s

    def must_compute(self, now_wall_s: float, timeout_s: float, stall_timeout_s: float,
                     publishing) -> bool:
        """The pending sample must be computed now with the latest values: it waited
        ``timeout_s`` and a late input has no publisher (``publishing(name)`` is False), or it
        waited ``stall_timeout_s`` (the larger of the two counts)."""
        if self._pending is None:
            return False
        waited = now_wall_s - self._pending_since
        if waited < timeout_s:
            return False
        late = self.missing(self._pending)
        return (not late or waited >= stall_timeout_s
                or not all(publishing(name) for name in late))

    def done(self) -> None:
        self._pending = None
