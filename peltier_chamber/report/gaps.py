"""The gaps of a resumed trial (``docs/resume.md``): stretches of chamber time with no sample.

A hardware trial resumed after the host was down continues on the device's clock, which kept
counting: the samples between the last whole sample the complete parts hold and the first one
of the resumed run were never recorded (the host was down, or they were in the part it never
closed). Each such gap is recorded twice:

* in ``trial.json``: the resume entry of ``starts`` gets ``gap`` (``start_s``, ``end_s``,
  ``length_s``, ``missing_samples``, ``profile_start_s``, ``profile_end_s``,
  ``clock_restarted``), written by ``chamber_bringup`` when the first sample came;
* in the bag: every ``/diagnostics`` status of the resumed ``reference_player`` carries the same
  values as ``gap_*`` keys (its first one is a WARN stating the gap).

:func:`trial_gaps` reads ``trial.json`` and, for a resume entry without a ``gap`` (the
supervisor died before writing it), the first player status that carries one in the resume's
parts. The report keeps the gaps out of its metrics (there are no samples in them; the
time-integral indices skip their length) and counts their samples apart from the samples each
topic is missing.
"""
from __future__ import annotations

import math

KEYS = ('start_s', 'end_s', 'length_s', 'missing_samples')


def _valid(gap) -> bool:
    return isinstance(gap, dict) and all(
        isinstance(gap.get(k), (int, float)) and math.isfinite(gap[k]) for k in KEYS)


def trial_gaps(scan) -> list[dict]:
    """The trial's gaps in time order (see the module docstring)."""
    gaps = []
    for entry in scan.info.get('starts', []) or []:
        if not isinstance(entry, dict) or entry.get('kind') != 'resume':
            continue
        gap = entry.get('gap')
        if not _valid(gap) and scan.info.get('plant') == 'hardware':
            gap = _gap_in_bag(scan, entry.get('first_part', ''))
        if _valid(gap):
            gaps.append({k: gap[k] for k in gap})
    return sorted(gaps, key=lambda g: g['start_s'])


def _gap_in_bag(scan, first_part: str) -> dict | None:
    """The first reference_player status with ``gap_*`` values in the parts from
    ``first_part`` on (the bag's own record of the gap)."""
    from rosbags.highlevel import AnyReader
    from ..nodes.resume import gap_from_values
    from ..recording.bag import make_typestore
    name = f'{scan.namespace.rstrip("/")}/reference_player'
    parts = [p for p in scan.parts if p.path.name >= first_part][:3]   # the first statuses
    for part in parts:
        try:
            with AnyReader([part.path], default_typestore=make_typestore()) as reader:
                conns = [c for c in reader.connections if c.topic == '/diagnostics']
                for conn, _, raw in reader.messages(connections=conns):
                    for st in reader.deserialize(raw, conn.msgtype).status:
                        if st.name == name:
                            gap = gap_from_values({kv.key: kv.value for kv in st.values})
                            if gap is not None:
                                return gap
        except Exception:  # noqa: BLE001 - a part that does not read is the report's to say
            return None
    return None


def gap_line(gap: dict) -> str:
    """One line per gap: start, end, length and the samples it misses."""
    return (f'gap (resumed after the host was down): chamber time {gap["start_s"]:.3f} s to '
            f'{gap["end_s"]:.3f} s, {gap["length_s"]:.3f} s, {gap["missing_samples"]:,} '
            'samples missing (not in the metrics)'
            + ('; the chamber clock restarted (device reboot): length from the host\'s UTC clock'
               if gap.get('clock_restarted') else ''))


def cut_times(gaps) -> tuple:
    """``(end_s, removed_s)`` per gap, for the time-integral indices: the gap's length less one
    sample spacing is taken out of the time axis after it."""
    out = []
    for g in gaps:
        spacing = g['length_s'] / (g['missing_samples'] + 1)
        out.append((float(g['end_s']), float(g['length_s'] - spacing)))
    return tuple(out)
