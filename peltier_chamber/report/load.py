"""Reading a trial bag for the report: what is in it (:func:`scan_bag`) and its samples, streamed.

A trial bag is a directory of consecutive parts ``part_NNNN/`` (``docs/recording.md``). The
report reads each part with ``rosbags``' ``Reader``, one message at a time, and aligns the stamped
chamber topics into rows (one per sample time) with :class:`Aligner`: reference, measured air,
measured face and face reference, with the duty in force at the sample. Nothing keeps a value per
sample; the rows go, chunk by chunk, into a consumer (the report's accumulators, a CSV file, or
:func:`load_series`'s arrays for short bags).

Stamped messages are logged at their header stamp, so the reader's time order is sample order.
A part closed on wall time (the recorder's flush) can cut one sample's topics across two parts:
the events of the times a part can share with a neighbour (those within the neighbour's span,
at most ``EDGE_S``) are therefore assembled from both (:func:`~peltier_chamber.report.summary.edges`,
:func:`~peltier_chamber.report.summary.stitch`).
"""
from __future__ import annotations

import heapq
import json
import math
from dataclasses import dataclass, field
from operator import itemgetter
from pathlib import Path

import numpy as np

from ..core.errors import DataError
from ..nodes.topics import SAMPLE_TEMPERATURES, TOPICS
from ..recording.bag import SIDECAR, make_typestore

# the row's stamped columns, in order; the first two are needed
COLUMNS = SAMPLE_TEMPERATURES
NEEDED = COLUMNS[:2]
OPTIONAL = COLUMNS[2:]
FLAGS = ('trial_complete', 'profile_complete')
READ = COLUMNS + ('duty', 'electrical_power') + FLAGS
assert all(name in TOPICS for name in READ)
EDGE_S = 600.0             # graph time at each end of a part assembled across the boundary
CHUNK_ROWS = 8192


@dataclass
class PartInfo:
    path: Path
    start_ns: int
    end_ns: int
    counts: dict[str, int]           # chamber topic name -> messages in this part


@dataclass
class BagScan:
    """What a trial bag holds, from its parts' metadata and ``trial.json`` (nothing decoded)."""

    root: Path
    namespace: str
    topics: dict[str, str]           # short name -> full topic name in the bag
    parts: list[PartInfo]
    unclosed: list[Path]             # part directories without metadata.yaml (not readable)
    info: dict = field(default_factory=dict)

    @property
    def start_ns(self) -> int:
        return self.parts[0].start_ns

    @property
    def end_ns(self) -> int:
        return max(p.end_ns for p in self.parts)

    def count(self, name: str) -> int:
        return sum(p.counts.get(name, 0) for p in self.parts)


def _open_reader(path: Path):
    from rosbags.rosbag2 import Reader
    try:
        r = Reader(path)
        r.open()
    except Exception as exc:  # noqa: BLE001 - rosbags raises several kinds for a damaged part
        raise DataError(f'bag part {path}: cannot be read ({exc}); move it out of the bag '
                        'directory to report on the other parts') from exc
    return r


def scan_bag(bag, namespace: str | None = None) -> BagScan:
    """The parts of ``bag`` (a trial directory or a single rosbag2 bag), the chamber's topics and
    ``trial.json``; a clear :class:`DataError` when it is not a readable trial bag."""
    root = Path(bag)
    if not root.exists():
        raise DataError(f'bag {root}: no such directory')
    if not root.is_dir():
        raise DataError(f'bag {root}: not a directory (a trial bag is a directory holding '
                        'part_0000/, part_0001/, ... or one rosbag2 bag with metadata.yaml)')
    if (root / 'metadata.yaml').is_file():
        dirs = [root]
    else:
        dirs = sorted(p for p in root.glob('part_*') if p.is_dir())
    unclosed = [p for p in dirs if not (p / 'metadata.yaml').is_file()]
    closed = [p for p in dirs if (p / 'metadata.yaml').is_file()]
    if not closed:
        what = (f'{len(unclosed)} part(s) without metadata.yaml (never closed: the recorder was '
                'killed while writing them)' if unclosed else
                'no part_NNNN/metadata.yaml and no metadata.yaml')
        raise DataError(f'bag {root}: no complete rosbag2 bag in it ({what})')
    info = {}
    sidecar = root / SIDECAR
    if sidecar.is_file():
        try:
            info = json.loads(sidecar.read_text())
        except (OSError, ValueError) as exc:
            raise DataError(f'{sidecar}: not readable JSON ({exc})') from exc
    found: dict[str, set[str]] = {}
    parts = []
    for p in closed:
        r = _open_reader(p)
        try:
            counts: dict[str, int] = {}
            for c in r.connections:
                found.setdefault(c.topic, set())
                counts[c.topic] = counts.get(c.topic, 0) + c.msgcount
            start, end = (r.start_time, r.end_time) if r.message_count else (0, 0)
        finally:
            r.close()
        parts.append((p, start, end, counts))
    spaces = sorted({t.rpartition('/')[0] for t in found if t.endswith('/air_temperature')})
    if namespace is not None:
        ns = '/' + namespace.strip('/') if namespace.strip('/') else ''
        if ns not in spaces:
            raise DataError(f'bag {root}: no chamber {namespace!r} in it (chambers: '
                            f'{spaces or "none"})')
    elif len(spaces) > 1:
        raise DataError(f'bag {root}: holds several chambers {spaces}: name one')
    else:
        ns = spaces[0] if spaces else info.get('namespace', '/chamber').rstrip('/')
    # profile_start (a pre-conditioned trial: the chamber time its profile began) is read on
    # its own (report.compute), not aligned into rows
    topics = {n: (n if n.startswith('/') else f'{ns}/{n}') for n in READ + ('profile_start',)}
    missing = [n for n in NEEDED if topics[n] not in found]
    if missing:
        raise DataError(f'bag {root}: no messages on the topic(s) {list(missing)} (needed: '
                        f'{list(NEEDED)}; found: {sorted(found)})')
    by_full = {full: n for n, full in topics.items()}
    infos = [PartInfo(p, s, e, {by_full[t]: k for t, k in c.items() if t in by_full})
             for p, s, e, c in parts if s or e or c]
    infos.sort(key=lambda pi: pi.start_ns)
    return BagScan(root, ns, topics, infos, unclosed, info)


class Aligner:
    """Rows from time-ordered events ``(t_ns, name, value)``: the stamped columns of one sample
    time form a row, emitted once an event of a later time arrives (or at :meth:`flush`) and only
    if its reference and air are both present; ``duty`` is held from its latest event at or
    before the row's time. Rows go to ``sink(t_ns, values)`` in chunks (``values``: an
    ``(n, 5)`` array: the four columns and the duty, NaN where absent)."""

    def __init__(self, sink, duty: float = math.nan) -> None:
        self.sink = sink
        self.duty = duty
        self.incomplete = 0           # sample times with some topic but not reference and air
        self._t = None
        self._row = [math.nan] * 4
        self._has = [False] * 4
        self._times: list[int] = []
        self._rows: list[tuple] = []
        self._col = {n: i for i, n in enumerate(COLUMNS)}

    def event(self, t_ns: int, name: str, value: float) -> None:
        if t_ns != self._t:
            if self._t is not None:
                self._emit()
            self._t = t_ns
        if name == 'duty':
            self.duty = value
            return
        i = self._col[name]
        self._row[i] = value
        self._has[i] = True

    def _emit(self) -> None:
        has = self._has
        if has[0] and has[1]:
            self._times.append(self._t)
            self._rows.append((*self._row, self.duty))
            if len(self._rows) >= CHUNK_ROWS:
                self._push()
        elif has[0] or has[1] or has[2] or has[3]:
            self.incomplete += 1
        self._row = [math.nan] * 4
        self._has = [False] * 4

    def _push(self) -> None:
        if self._rows:
            self.sink(np.array(self._times, dtype=np.int64), np.array(self._rows, dtype=float))
            self._times, self._rows = [], []

    def flush(self) -> None:
        if self._t is not None:
            self._emit()
            self._t = None
        self._push()


def read_events(scan: BagScan, part: PartInfo, names=READ, start_ns=None, stop_ns=None):
    """``(t_ns, name, value)`` of one part, in time order (optionally within a time window)."""
    store = make_typestore()
    wanted = {scan.topics[n]: n for n in names}
    r = _open_reader(part.path)
    try:
        conns = [c for c in r.connections if c.topic in wanted]
        if not conns:               # none of them in this part (rosbags would read all)
            return
        kind = {c.id: (wanted[c.topic], _decoder(store, c.msgtype)) for c in conns}
        kw = {}
        if start_ns is not None:
            kw = {'start': start_ns, 'stop': stop_ns}
        for conn, t_ns, raw in r.messages(connections=conns, **kw):
            name, value = kind[conn.id]
            yield t_ns, name, value(raw)
    finally:
        r.close()


def _decoder(store, msgtype: str):
    """The value of a CDR message of ``msgtype``: ``store.deserialize_cdr``
    with its lookups done once (rosbags' generated little-endian decoder; other encodings go
    through the general call)."""
    msgdef = store.get_msgdef(msgtype)
    le, cls = msgdef.deserialize_cdr_le, msgdef.cls
    field = 'temperature' if msgtype == 'sensor_msgs/msg/Temperature' else 'data'

    def value(raw):
        msg = le(raw[4:], 0, cls, store)[0] if raw[1] == 1 else \
            store.deserialize_cdr(raw, msgtype)
        return float(getattr(msg, field))
    return value


def load_series(bag, namespace: str | None = None) -> dict[str, np.ndarray]:
    """Every aligned sample of a (short) bag as arrays: ``t_s`` and one array per column and
    ``duty`` (NaN where absent), ``electrical_power_w`` (every message). Memory grows with the
    trial: the report streams instead (:mod:`peltier_chamber.report`)."""
    scan = scan_bag(bag, namespace)
    times, rows, power = [], [], []
    al = Aligner(lambda t, v: (times.append(t), rows.append(v)))
    # the parts' events merged in time order: a sample cut across two parts has its topics in
    # both, and a topic's cut need not be another's (each drains on its own)
    for t_ns, name, v in heapq.merge(*(read_events(scan, p) for p in scan.parts),
                                     key=itemgetter(0)):
        if name == 'electrical_power':
            power.append(v)
        elif name not in FLAGS:
            al.event(t_ns, name, v)
    al.flush()
    if not rows or sum(len(t) for t in times) < 2:
        raise DataError(f'bag {bag}: fewer than 2 samples with both reference and air')
    t = np.concatenate(times)
    v = np.concatenate(rows)
    out = {'t_s': t / 1e9}
    for i, name in enumerate(COLUMNS):
        out[name] = v[:, i]
    out['duty'] = v[:, 4]
    out['electrical_power_w'] = np.array(power, dtype=float)
    return out
