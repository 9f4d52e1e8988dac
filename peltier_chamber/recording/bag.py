"""rosbag2 bags of a chamber trial, written and read with ``rosbags`` (no ROS runtime).

Layout: a trial bag ``BAG/`` is a directory of consecutive, individually complete rosbag2 bags
``BAG/part_0000/``, ``BAG/part_0001/``, ... (metadata version 9, MCAP by default or sqlite3).
A part is closed and the next opened when it spans ``split_duration_s`` of graph time, when its
file exceeds ``split_size_mb``, or when ``flush_interval_s`` of wall time has passed since it was
opened: a closed part is complete on disk, so a hard kill loses at most the part being written
(at most one flush interval). Every message goes to exactly one part. Each part opens on its own
in ``ros2 bag``, Foxglove, PlotJuggler or ``rosbags``; :func:`read_messages` reads them all in
time order.
"""
from __future__ import annotations

import functools
import json
import os
import threading
import time
from dataclasses import dataclass
from operator import itemgetter
from pathlib import Path

import numpy as np

from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from ..core.errors import PeltierChamberError

STORAGES = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}
CUSTOM_MSGS = ('LoopState', 'ReferencePreview')

class RecordingError(PeltierChamberError):
    """The bag cannot be written (path, permissions, disk)."""


def msg_dir() -> Path:
    """``peltier_chamber_msgs/msg`` in the source tree (the package is installed as a link)."""
    here = Path(__file__).resolve().parents[2] / 'peltier_chamber_msgs' / 'msg'
    if here.is_dir():
        return here
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        p = Path(prefix) / 'share' / 'peltier_chamber_msgs' / 'msg'
        if p.is_dir():
            return p
    raise RecordingError('cannot find the peltier_chamber_msgs message definitions')


@functools.lru_cache(maxsize=1)
def make_typestore():
    """Jazzy's standard types plus the custom messages of peltier_chamber_msgs (built once per
    process, about a second: callers share it and must not register more types in it)."""
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for name in CUSTOM_MSGS:
        text = (msg_dir() / f'{name}.msg').read_text()
        types.update(get_types_from_msg(text, f'peltier_chamber_msgs/msg/{name}'))
    store.register(types)
    return store


SIDECAR = 'trial.json'     # how the trial was made (peltier-chamber run), and its parts


def check_writable(root: Path, allow_parts: bool = False) -> None:
    """Refuse an unusable bag path before the trial starts (``allow_parts``: a trial folder
    that new parts will be appended to)."""
    root = Path(root)
    if root.exists() and not allow_parts and any(p.name != SIDECAR for p in root.iterdir()):
        raise RecordingError(f'bag {root}: exists and is not empty (choose a new directory)')
    try:
        root.mkdir(parents=True, exist_ok=True)
        probe = root / '.write-test'
        probe.write_bytes(b'\0' * 4096)
        probe.unlink()
    except OSError as exc:
        raise RecordingError(f'bag {root}: cannot write: {exc.strerror or exc}') from exc
    free = free_bytes(root)
    if free < 16 * 2**20:
        raise RecordingError(f'bag {root}: only {free / 2**20:.1f} MiB free on the device')


# what a recording needs per sample (all topics of one sample, the default trial with the
# preview): 2,860 MiB for the 3,110,401 samples of the 36-day soak in MCAP (docs/unattended.md)
BYTES_PER_SAMPLE = {'mcap': 965}
DISK_FLOOR_BYTES = 256 * 2**20     # below this much free space the recording is in danger now
DISK_RATE_AFTER_S = 60.0           # wall time of writing before its rate means something


def free_bytes(path) -> int:
    """Bytes the current user may still write on the device holding ``path``."""
    st = os.statvfs(path)
    return st.f_bavail * st.f_frsize


def space_needed(samples: int, storage: str) -> int | None:
    """About the bytes a trial of ``samples`` samples records (None: no figure for that
    storage)."""
    per = BYTES_PER_SAMPLE.get(storage)
    return None if per is None else int(samples * per)


def _existing(root) -> Path:
    probe = Path(root)
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    return probe


def space_warning(root, samples: int, storage: str, free: int | None = None) -> str:
    """A warning when the device of ``root`` has less free space than the trial will record
    (``''`` when it has enough or there is no figure for the storage).

    >>> space_warning('/x', 3_110_401, 'mcap', free=1024 * 2**20)[:72]
    'bag /x: the trial records about 2862 MiB (965 bytes a sample in mcap), o'
    """
    found = space_warnings([(root, samples, storage)], free)
    return found[0] if found else ''


def space_warnings(trials, free: int | None = None) -> list[str]:
    """:func:`space_warning` for several trials ``(root, samples, storage)`` at once: those
    whose bags share a device count together (``free`` given: one device for all). Returns
    one warning per device short of space (none when all fit).

    >>> space_warnings([('/a', 1_000_000, 'mcap'), ('/b', 1_000_000, 'mcap')], 1500 * 2**20)
    ['bags /a, /b: the 2 trials record about 1841 MiB together (965 bytes a sample in mcap), only 1500 MiB are free on their device: the recording stops at about 81 % of the trials (free space, or choose another path)']
    """
    groups: dict = {}
    for root, samples, storage in trials:
        need = space_needed(samples, storage)
        if need is None:
            continue
        dev = None if free is not None else os.stat(_existing(root)).st_dev
        groups.setdefault(dev, []).append((root, need, storage))
    out = []
    for dev, members in groups.items():
        room = free if free is not None else free_bytes(_existing(members[0][0]))
        need = sum(m[1] for m in members)
        if room >= need:
            continue
        kinds = ', '.join(sorted({f'{BYTES_PER_SAMPLE[m[2]]} bytes a sample in {m[2]}'
                                  for m in members}))
        if len(members) == 1:
            head = f'bag {members[0][0]}: the trial records about {need / 2**20:.0f} MiB'
            tail, where = 'the trial', 'the device'
        else:
            head = (f'bags {", ".join(str(m[0]) for m in members)}: the {len(members)} trials '
                    f'record about {need / 2**20:.0f} MiB together')
            tail, where = 'the trials', 'their device'
        out.append(f'{head} ({kinds}), only {room / 2**20:.0f} MiB are free on {where}: the '
                   f'recording stops at about {100.0 * room / need:.0f} % of {tail} (free '
                   'space, or choose another path)')
    return out


def disk_problem(free: int, written: int, elapsed_s: float, warn_h: float, *,
                 still_to_write: int | None = None, active: bool = False,
                 device_rate_b_per_s: float | None = None) -> str:
    """What is wrong with the space left for a running recording, in words (``''``: nothing):
    less than :data:`DISK_FLOOR_BYTES` free; or, once it has written for
    :data:`DISK_RATE_AFTER_S`, the device filling up within ``warn_h`` hours of wall time at the
    rate it has written so far (``written`` bytes in ``elapsed_s``; ``warn_h`` 0: no forecast)
    before the trial has written what it still will (``still_to_write`` bytes; None: unknown,
    the forecast alone decides). ``device_rate_b_per_s``: how fast the device's free space has
    fallen (other writers too: a second chamber's recorder, a log); when 25 % faster than the
    trial's own writes the forecast takes it, and the rest of the trial counts as fitting only
    if the others' share of it fits too. A problem ``active`` now clears only with a margin
    (64 MiB over the floor, 10 % over what is still to write, 25 % over ``warn_h``), so a value
    on the edge does not raise and clear the alarm at every check.

    >>> disk_problem(100 * 2**20, 10**6, 100.0, 24.0)
    'only 100 MiB free on the device'
    >>> disk_problem(1000 * 2**20, 360 * 10**6, 3600.0, 24.0)     # 100 kB/s: 10,486 s
    'the disk fills up in about 2.9 h at the rate the trial writes (1000 MiB free)'
    >>> disk_problem(1000 * 2**20, 360 * 10**6, 30.0, 24.0)       # too early to tell
    ''
    >>> disk_problem(1000 * 2**20, 36 * 10**6, 3600.0, 24.0)      # 29.1 h left
    ''
    >>> disk_problem(1000 * 2**20, 360 * 10**6, 3600.0, 24.0, still_to_write=900 * 2**20)
    ''
    >>> disk_problem(1000 * 2**20, 360 * 10**6, 3600.0, 24.0, still_to_write=2000 * 2**20)[:61]
    'the disk fills up in about 2.9 h at the rate the trial writes'
    >>> disk_problem(1000 * 2**20, 36 * 10**6, 3600.0, 24.0, device_rate_b_per_s=1e5)[:91]
    'the disk fills up in about 2.9 h at the rate the device fills (10.0 x what the trial writes'
    """
    floor = DISK_FLOOR_BYTES + (64 * 2**20 if active else 0)
    if free < floor:
        return f'only {free / 2**20:.0f} MiB free on the device'
    if warn_h <= 0 or elapsed_s < DISK_RATE_AFTER_S or written <= 0:
        return ''
    margin = 1.1 if active else 1.0
    own = written / elapsed_s
    rate, share = own, 1.0
    if device_rate_b_per_s is not None and device_rate_b_per_s > 1.25 * own:   # not the
        # part still open, which the device has and the trial's count has not yet
        rate, share = device_rate_b_per_s, device_rate_b_per_s / own
    if still_to_write is not None and free >= margin * still_to_write * share:
        return ''                     # the rest of the trial fits, however fast it writes
    hours = free / rate / 3600.0
    if hours < warn_h * (1.25 if active else 1.0):
        rest = '' if still_to_write is None else \
            f'; the trial still records about {still_to_write / 2**20:.0f} MiB'
        how = ('the rate the trial writes' if share == 1.0 else
               f'the rate the device fills ({share:.1f} x what the trial writes: other '
               'writers on it)')
        return (f'the disk fills up in about {hours:.1f} h at {how} '
                f'({free / 2**20:.0f} MiB free{rest})')
    return ''


@dataclass
class _Topic:
    msgtype: str
    qos: tuple
    count: int = 0


class RotatingBagWriter:
    """Writes a trial as consecutive complete bag parts (see the module docstring).

    Every ``rosbags`` call (open, write, close of a part) runs in the writer's own thread while
    the caller waits: SIGINT raises ``KeyboardInterrupt`` in the main thread at any bytecode,
    and must not cut a part's rotation or close in half (a half-opened ``Writer`` then fails
    its ``close`` on ``assert self.storage``, a half-closed one leaves a part without
    metadata). An interrupt that arrives while a call runs is re-raised when the call has
    finished, so the writer's state is always whole, and :meth:`close` is idempotent.

    After each part is closed, ``trial.json`` in the bag directory gets a ``recording`` entry:
    each part's wall-clock opening and closing time (UTC), graph-time span and message count
    (the entries of parts written by an earlier run of the trial are kept). ``append=True``
    continues an existing trial folder: new parts are numbered after the highest one there, and
    no part is ever overwritten (rosbags refuses an existing part directory).
    ``on_rotate``, if set (on the class or the instance), is called as ``on_rotate(writer,
    closed_part)`` in the writer's thread between closing a part and opening the next: a test
    hook for the moment SIGINT is most harmful.
    """

    on_rotate = None

    def __init__(self, root: str | os.PathLike, *, storage: str = 'mcap', typestore=None,
                 split_duration_s: float = 86400.0, split_size_mb: float = 512.0,
                 flush_interval_s: float = 60.0, wall_clock=time.monotonic,
                 append: bool = False) -> None:
        if storage not in STORAGES:
            raise RecordingError(f'storage {storage!r}: must be one of {sorted(STORAGES)}')
        self.root = Path(root)
        if append and self.root.is_dir():      # a resumed trial: new parts after the last
            check_writable(self.root, allow_parts=True)
        else:
            check_writable(self.root)
        self.storage = storage
        self.typestore = typestore or make_typestore()
        self._split_ns = int(split_duration_s * 1e9)
        self._split_bytes = split_size_mb * 2**20
        self._flush_s = flush_interval_s
        self._wall = wall_clock
        self.topics: dict[str, _Topic] = {}
        self._writer = None
        self._conns = {}
        self._part = max([int(p.name[5:]) for p in self.root.glob('part_[0-9]*')
                          if p.name[5:].isdigit()], default=-1)
        self._part_start_ns = None
        self._opened_wall = 0.0
        self.parts: list[Path] = []
        self._closed_bytes = 0            # on disk in this writer's closed parts
        self.records: list[dict] = []         # one per part: wall-clock and graph-time span
        self.messages = 0
        self.closed = False
        self.interrupts_deferred = 0          # KeyboardInterrupts that waited for a call
        self.interrupted = threading.Event()  # set when the first one arrives
        self._pool = None

    # -- every rosbags call goes through here -------------------------------------------------
    def _call(self, fn, *args):
        """``fn(*args)`` in the writer thread; the caller waits for it to finish even when a
        KeyboardInterrupt arrives meanwhile, then re-raises the interrupt."""
        if self._pool is None:
            from concurrent.futures import ThreadPoolExecutor
            self._pool = ThreadPoolExecutor(1, thread_name_prefix='bag-writer')
        fut = self._pool.submit(fn, *args)
        interrupt = None
        while True:
            try:
                result = fut.result()
                break
            except KeyboardInterrupt as exc:
                interrupt = exc
                self.interrupts_deferred += 1
                self.interrupted.set()
        if interrupt is not None:
            raise interrupt
        return result

    def add_topic(self, topic: str, msgtype: str, offered_qos=()) -> None:
        self.topics[topic] = _Topic(msgtype, tuple(offered_qos))
        if self._writer is not None:
            self._call(self._add_connection, topic)

    def _add_connection(self, topic: str) -> None:
        t = self.topics[topic]
        self._conns[topic] = self._writer.add_connection(
            topic, t.msgtype, typestore=self.typestore, offered_qos_profiles=list(t.qos))

    def _open(self, start_ns: int) -> None:
        path = self.root / f'part_{self._part + 1:04d}'
        w = Writer(path, version=9, storage_plugin=STORAGES[self.storage])
        w.open()
        self._part += 1
        self._writer = w
        self._conns = {}
        for topic in self.topics:
            self._add_connection(topic)
        self._part_start_ns = start_ns
        self._opened_wall = self._wall()
        self.parts.append(path)
        self.records.append({'part': path.name, 'opened_utc': _utc_now(), 'closed_utc': None,
                             'graph_start_ns': None, 'graph_end_ns': None, 'messages': 0})

    def _close_part(self) -> None:
        if self._writer is not None:
            w, self._writer = self._writer, None
            w.close()
            try:
                self._closed_bytes += self._part_bytes()
            except OSError:
                pass
            self.records[-1]['closed_utc'] = _utc_now()
            self._write_sidecar()

    def _write_sidecar(self, failed: str = '') -> None:
        path = self.root / SIDECAR
        try:
            info = json.loads(path.read_text()) if path.is_file() else {}
        except (OSError, ValueError):
            return                            # not ours to repair; the parts are what count
        mine = {r['part'] for r in self.records}
        earlier = [r for r in info.get('recording', {}).get('parts', [])
                   if isinstance(r, dict) and r.get('part') not in mine]   # a resumed trial's
        info['recording'] = {'storage': self.storage, 'closed': self.closed,
                             'failed': failed, 'messages': self.messages,
                             'parts': earlier + self.records}
        tmp = path.with_suffix('.json.tmp')
        try:
            tmp.write_text(json.dumps(info, indent=2) + '\n')
            tmp.replace(path)
        except OSError:
            pass                              # a full disk: the closed parts still count

    def _part_bytes(self) -> int:
        path = self.parts[-1]
        return sum(f.stat().st_size for f in path.iterdir() if f.is_file())

    def bytes_written(self) -> int:
        """Bytes on disk of the parts this writer wrote (a resumed trial's older ones not):
        each closed part counted once when it closed, the open one measured now."""
        total = self._closed_bytes
        if self._writer is not None and self.parts:
            try:
                total += self._part_bytes()
            except OSError:          # a part renamed or removed under us: not ours to count
                pass
        return total

    def graph_span_ns(self) -> int:
        """Graph time from this writer's first message to its last (0 before two)."""
        lo = [r['graph_start_ns'] for r in self.records if r['graph_start_ns'] is not None]
        hi = [r['graph_end_ns'] for r in self.records if r['graph_end_ns'] is not None]
        return max(hi) - min(lo) if lo and hi else 0

    def write(self, topic: str, t_ns: int, data) -> None:
        """Append one serialized (CDR) message at graph time ``t_ns``."""
        self.write_batch([(t_ns, topic, data)])

    def write_batch(self, batch: list) -> None:
        """Append ``(t_ns, topic, cdr_bytes)`` messages, each topic's in time order (a drained
        batch, topic by topic). The wall clock (flush interval) is read once per call and the
        part size checked every 4,096 messages. Only a batch that crosses a graph-time split
        is sorted, so that every message before the split goes to the earlier part (storage
        order within a part does not matter: readers order by time)."""
        if not batch:
            return
        if self.closed:
            raise RecordingError(f'bag {self.root}: written after it was closed')
        self._call(self._write_batch, batch)

    def _write_batch(self, batch: list) -> None:
        first = min(batch, key=itemgetter(0))[0]
        last = max(batch, key=itemgetter(0))[0]
        if self._writer is None:
            self._open(first)
        elif self._wall() - self._opened_wall >= self._flush_s:
            self._rotate(first)
        limit = self._part_start_ns + self._split_ns
        if last >= limit:
            batch = sorted(batch, key=itemgetter(0))
        write, conns, topics = self._writer.write, self._conns, self.topics
        rec = self.records[-1]
        lo = hi = None
        n = 0
        for t_ns, topic, data in batch:
            if t_ns >= limit:
                rec.update(graph_start_ns=_lo(rec['graph_start_ns'], lo),
                           graph_end_ns=_hi(rec['graph_end_ns'], hi),
                           messages=rec['messages'] + n)
                lo = hi = None
                n = 0
                self._rotate(t_ns)
                rec = self.records[-1]
                limit = self._part_start_ns + self._split_ns
                write, conns = self._writer.write, self._conns
            write(conns[topic], t_ns, data)
            topics[topic].count += 1
            n += 1
            lo = t_ns if lo is None or t_ns < lo else lo
            hi = t_ns if hi is None or t_ns > hi else hi
        rec.update(graph_start_ns=_lo(rec['graph_start_ns'], lo),
                   graph_end_ns=_hi(rec['graph_end_ns'], hi), messages=rec['messages'] + n)
        before, self.messages = self.messages, self.messages + len(batch)
        if self.messages // 4096 != before // 4096 and self._part_bytes() >= self._split_bytes:
            self._close_part()       # the next message opens the next part

    def rotate(self, t_ns: int) -> None:
        """Close the current part (complete on disk) and start the next at ``t_ns``."""
        self._call(self._rotate, t_ns)

    def _rotate(self, t_ns: int) -> None:
        closed = self.parts[-1] if self._writer is not None else None
        self._close_part()
        hook = vars(self).get('on_rotate') or type(self).on_rotate
        if hook is not None and closed is not None:
            hook(self, closed)
        self._open(t_ns)

    def close(self, failed: str = '') -> None:
        """Close the open part (complete on disk) and record the parts in ``trial.json``;
        ``failed``: why the recording stopped early. A second call does nothing."""
        if self.closed:
            return
        self._call(self._close, failed)
        pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown(wait=False)

    def _close(self, failed: str) -> None:
        if self.closed:
            return
        try:
            self._close_part()
        finally:
            self.closed = True
            self._write_sidecar(failed)

    def abort(self) -> None:
        def _abort():
            if self._writer is not None:
                w, self._writer = self._writer, None
                w.abort()
            self.closed = True
        if not self.closed:
            self._call(_abort)


def _lo(a, b):
    return b if a is None else a if b is None else min(a, b)


def _hi(a, b):
    return b if a is None else a if b is None else max(a, b)


def _utc_now() -> str:
    from datetime import datetime, timezone
    return datetime.now(timezone.utc).isoformat(timespec='milliseconds')


def held_at(t_query, t_events, values) -> np.ndarray:
    """The value of an unstamped command topic (e.g. ``duty``) in force at each query time:
    the last event at or before it (the first one before any event), same time unit for both."""
    t_events = np.asarray(t_events)
    values = np.asarray(values, dtype=float)
    idx = np.searchsorted(t_events, np.asarray(t_query), side='right') - 1
    return values[np.clip(idx, 0, values.size - 1)]


def complete_parts(root: str | os.PathLike) -> list[Path]:
    """Parts with a metadata.yaml (a part being written when the recorder was killed has none)."""
    root = Path(root)
    if (root / 'metadata.yaml').is_file():       # a plain single bag
        return [root]
    parts = sorted(p for p in root.glob('part_*') if (p / 'metadata.yaml').is_file())
    if not parts:
        raise RecordingError(f'bag {root}: no complete rosbag2 bag in it')
    return parts


def read_messages(root: str | os.PathLike, topics=None):
    """Yield (topic, t_ns, decoded message) over every complete part, in time order."""
    from rosbags.highlevel import AnyReader
    store = make_typestore()
    with AnyReader(complete_parts(root), default_typestore=store) as reader:
        conns = [c for c in reader.connections if topics is None or c.topic in topics]
        for conn, t_ns, raw in reader.messages(connections=conns):
            yield conn.topic, t_ns, reader.deserialize(raw, conn.msgtype)
