"""Resume an interrupted trial from its folder (``peltier-chamber run --resume DIR``,
``chamber_bringup --resume DIR``; one process or one process per node; ``docs/resume.md``).

A trial folder holds ``trial.json`` (how the trial was made) and consecutive bag parts
``part_0000/``, ``part_0001/``, ... of which every closed one is complete on disk; a hard kill
leaves at most the part being written without its ``metadata.yaml``. :func:`plan_resume` reads
the folder and refuses, with one line naming the file and what is wrong and without changing
anything, a folder that is not a trial, a ``trial.json`` of a newer version, a damaged part (a
part without metadata that is not the last, a part that does not read to its end), a trial that
is already complete, and a resume whose profile (path or content), controller set or plant
differ from the original. Otherwise it returns a :class:`ResumePlan`, whose
:meth:`ResumePlan.node_parameters` are the resumed chamber's start (the one path for every kind
of chamber):

* **Where**: the resume sample k_r = 1 + the last sample whose air, face, reference, face
  reference and duty are all in the complete parts. Samples before k_r come from the bag;
  k_r onward are simulated again (what the unclosed part held is not read, and not deleted).
* **Plant state**: the plant is rebuilt from its initial state (``trial.json``) by replaying
  every recorded duty (the ``output`` of ``face_loop/state``, stamped with its sample) of samples
  0 .. k_r - 1: the plant is deterministic in its duties (the sensor noise does not feed back
  into it), so this is the original trial's state at k_r, hidden states (heatsink, product load,
  humidity, dead-time lines) included. It is checked against ``plant_sim``'s own true-state
  reports (``air_true_c``, ``face_true_c`` at ``sample``, every 256 samples on
  ``/diagnostics``); when they disagree (a run-time change the bag does not hold: ``ambient_c``,
  ``door_open``), the plant is reset to the last report k_d and the duties of k_d .. k_r - 1
  are replayed instead, and the hidden states restart at the values ``reset`` gives them
  (``docs/unattended.md``). The sensors' noise sequence restarts from the seed.
* **Profile clock**: profile time at k_r = k_r dt - the offset of the original trial's profile
  clock (the reference player's last diagnostics: ``sample_t_s`` - ``profile_time_s``).
* **Hardware** (``--plant hardware``): nothing is replayed (the device is the plant and restarts
  from the zero duty its watchdog applied); the profile clock continues at the planned
  wall-clock position: profile time pt_last at the last recorded sample t_last, running with
  the chamber's (the device's) clock from there, so the first new sample plays pt_last + the
  time since; the gap is reported by the player and recorded in ``trial.json``
  (:func:`record_gap`).
* **Loops**: new loop nodes, from rest (zero integrators, zero duty): the same start as a
  fresh trial, the bumpless start of ``docs/unattended.md``.
* **Bag**: the recorder (parameter ``append``) writes new parts after the highest part index
  present; nothing is overwritten
  (rosbags refuses an existing part path).
* **Metrics**: the samples of the complete parts are read once into a
  :class:`~peltier_chamber.core.metrics.StreamingMetrics` and merged with the resumed run's, so
  the printed metrics cover the whole trial.

``trial.json`` gets a ``starts`` list: the original start and each resume (wall time, command,
first sample, parts).
"""
from __future__ import annotations

import hashlib
from collections import deque
import json
import math
import os
import time
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

from ..core.errors import PeltierChamberError
from ..core.metrics import StreamingMetrics
from .bringup import ChamberSpec
from .topics import SAMPLE_TEMPERATURES as STAMPED

TRIAL_JSON = 'trial.json'
TRIAL_JSON_VERSION = 1          # the trial.json layout this software reads and writes
PLANT_DIAG_EVERY = 256          # plant_sim's diagnostics carry the true state every 256 samples


class ResumeError(PeltierChamberError):
    """A resume refused: the message names the file and what is wrong."""


def profile_sha256(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def utc_now() -> str:
    return time.strftime('%Y-%m-%dT%H:%M:%SZ', time.gmtime())


def _write_json_atomic(path: Path, data: dict) -> None:
    tmp = path.with_name(path.name + '.tmp')
    tmp.write_text(json.dumps(data, indent=2) + '\n')
    os.replace(tmp, path)


def record_start(folder, command: str, **extra) -> None:
    """Add the original start to ``trial.json``'s ``starts`` list (``peltier-chamber run`` and
    ``chamber_bringup`` call it right after writing ``trial.json``)."""
    path = Path(folder) / TRIAL_JSON
    info = json.loads(path.read_text())
    info.setdefault('trial_json_version', TRIAL_JSON_VERSION)
    entry = {'kind': 'start', 'wall_time_utc': utc_now(), 'command': command,
             'first_sample': 0, **extra}
    prof = info.get('profile')
    if prof and Path(prof).is_file():
        entry['profile_sha256'] = profile_sha256(prof)
    info['starts'] = info.get('starts', []) + [entry]
    _write_json_atomic(path, info)


@dataclass
class ResumePlan:
    """Everything a resumed run needs (see the module docstring)."""

    folder: Path
    spec: ChamberSpec
    first_sample: int                  # k_r
    state_sample: int                  # k_d: plant_sim's last true-state report
    air_c: float                       # true air and face of the rebuilt plant at k_r
    face_c: float
    plant: object = field(repr=False)  # the plant at k_r (hidden states included)
    state_source: str                  # 'replay' (from sample 0) or 'report' (from k_d)
    state_deviation_c: float           # replay against the reports (max |diff|), degC
    profile_time_s: float              # profile clock at k_r
    next_part: int                     # index of the first new part
    complete_parts: list[str]
    unclosed_parts: list[str]
    previous: StreamingMetrics = field(repr=False, default_factory=StreamingMetrics)
    missing_duties: int = 0
    info: dict = field(default_factory=dict, repr=False)
    chamber_time_s: float = math.nan   # the profile clock reads profile_time_s at this time
    wall_time_s: float = math.nan      # hardware: UTC time of chamber_time_s (reboot fallback)
    hardware: bool = False
    precondition_samples: int = 0      # a pre-conditioned trial: its samples before the profile

    @property
    def t_s(self) -> float:
        return self.first_sample * self.spec.dt_s

    @property
    def preconditioning(self) -> bool:
        """The trial stopped while it pre-conditioned (its profile had not started): the
        resume pre-conditions again from the chamber's state, then plays the whole profile
        (``profile_time_s`` NaN: the player's fresh start)."""
        return math.isnan(self.profile_time_s)

    @property
    def samples_left(self) -> int:
        """Samples the resumed trial still records (its profile from ``profile_time_s`` on;
        all of it after a pre-conditioning, which adds its own): what the disk must still
        hold."""
        if self.preconditioning:
            return self.spec.samples
        return max(int((self.spec.duration_s - self.profile_time_s) // self.spec.dt_s), 0) + 1

    # --- the start state of the resumed chamber: one path for every kind of chamber ----------
    def node_parameters(self, state_file: str | None = None) -> dict[str, dict]:
        """The resumed chamber's start as node parameters (in one process and one process
        per node alike): ``reference_player``'s profile clock (profile time
        ``profile_time_s`` at ``chamber_time_s``, running on from there) and, simulated,
        ``plant_sim``'s ``state_file`` (written by :meth:`write_start_state`: sample k_r and
        the replayed plant). The loops get nothing: they start from rest."""
        out = {'reference_player': {
            'start_profile_time_s': float(self.profile_time_s),
            'start_chamber_time_s': float(self.chamber_time_s),
            'start_wall_time_s': float(self.wall_time_s), 'dt_s': float(self.spec.dt_s)}}
        if not self.hardware:
            if not state_file:
                raise ResumeError(f'{self.folder}: a simulated resume needs plant_sim\'s '
                                  'state_file')
            out['plant_sim'] = {'state_file': str(state_file)}
        return out

    def write_start_state(self, path) -> None:
        """plant_sim's start state (``core/lockstep.py`` format, ``kind: start``): sample k_r
        and the replayed plant, hidden states included."""
        from ..core.lockstep import write_start_state
        write_start_state(path, self.first_sample, self.plant, time.time(),
                          trial=str(self.folder))

    # --- hooks of run_graph (in-process chambers) ----------------------------------------------
    def check_recorder(self, recorder) -> None:
        """The recorder (parameter ``append``) writes its first part where the plan says."""
        nxt = recorder.writer._part + 1
        if nxt != self.next_part or recorder.writer.parts:
            raise ResumeError(f'{self.folder}: the recorder would write part_{nxt:04d}, the '
                              f'resume expects part_{self.next_part:04d}')

    def check_nodes(self, nodes) -> None:
        """In one process: the nodes made from :meth:`node_parameters` start where the plan
        says (plant_sim at sample k_r with the replayed plant)."""
        by_name = {n.get_name(): n for n in nodes}
        if self.hardware:
            return
        sim = by_name['plant_sim'].sim
        from ..core.lockstep import plant_state
        if sim.k != self.first_sample or plant_state(sim.plant) != plant_state(self.plant):
            raise ResumeError(f'{self.folder}: plant_sim starts at sample {sim.k}, the resume '
                              f'at {self.first_sample}')

    def whole_trial_metrics(self, run: StreamingMetrics) -> StreamingMetrics:
        """The metrics of the samples before k_r (from the bag) merged with the resumed run's."""
        import copy
        acc = copy.deepcopy(self.previous)
        acc.merge(run)
        return acc

    def whole_trial_mae_c(self, run: StreamingMetrics) -> float:
        """The MAE of the whole trial so far (the samples before k_r and the resumed run's):
        what the progress line shows, without merging the histograms each time."""
        n = self.previous.err.n + run.err.n
        return (self.previous.sum_abs.value + run.sum_abs.value) / n if n else float('nan')

    def record(self, command: str) -> None:
        """Append this resume to ``trial.json``'s ``starts`` (call once the plan is accepted,
        before the graph starts)."""
        path = self.folder / TRIAL_JSON
        info = json.loads(path.read_text())
        info.setdefault('trial_json_version', TRIAL_JSON_VERSION)
        starts = info.get('starts') or [{'kind': 'start', 'first_sample': 0,
                                         'command': info.get('command', '')}]
        entry = {
            'kind': 'resume', 'wall_time_utc': utc_now(), 'command': command,
            'first_sample': self.first_sample, 't_s': self.t_s,
            'profile_time_s': _json_number(self.profile_time_s),
            'first_part': f'part_{self.next_part:04d}',
            'complete_parts': self.complete_parts, 'unclosed_parts': self.unclosed_parts}
        if self.hardware:
            # the device was the plant: the profile clock continues from the last whole
            # sample at the chamber's clock (the gap is recorded when the first sample comes)
            entry.update(t_s=self.chamber_time_s, last_sample_t_s=self.chamber_time_s,
                         last_sample_utc_s=_json_number(self.wall_time_s),
                         plant_state={'source': 'device'})
        else:
            entry['plant_state'] = {
                'source': self.state_source, 'air_true_c': self.air_c,
                'face_true_c': self.face_c, 'last_report_sample': self.state_sample,
                'deviation_from_reports_c': self.state_deviation_c,
                'samples_without_duty': self.missing_duties}
        starts.append(entry)
        info['starts'] = starts
        _write_json_atomic(path, info)

    def record_gap(self, gap: dict) -> None:
        """The gap of a hardware resume (the reference player's ``gap_*`` diagnostics of the
        first new sample) into this resume's entry of ``trial.json``."""
        record_gap(self.folder, f'part_{self.next_part:04d}', gap)


def _json_number(v: float):
    return v if isinstance(v, (int, float)) and math.isfinite(v) else None


GAP_KEYS = ('gap_start_s', 'gap_end_s', 'gap_s', 'gap_missing_samples', 'gap_profile_start_s',
            'gap_profile_end_s', 'gap_clock_restarted')


def gap_from_values(values: dict) -> dict | None:
    """The resume gap in a reference player's diagnostics values (``gap_*`` keys, strings),
    as ``{'start_s', 'end_s', 'length_s', 'missing_samples', 'profile_start_s',
    'profile_end_s', 'clock_restarted'}``; None when the values hold none."""
    if 'gap_start_s' not in values:
        return None
    try:
        return {'start_s': float(values['gap_start_s']), 'end_s': float(values['gap_end_s']),
                'length_s': float(values['gap_s']),
                'missing_samples': int(float(values['gap_missing_samples'])),
                'profile_start_s': float(values['gap_profile_start_s']),
                'profile_end_s': float(values['gap_profile_end_s']),
                'clock_restarted': str(values.get('gap_clock_restarted')) == 'True'}
    except (KeyError, ValueError):
        return None


def record_gap(folder, first_part: str, gap: dict) -> None:
    """``gap`` into the resume entry of ``trial.json`` whose first part is ``first_part``
    (idempotent; the recorder rewrites trial.json too, so a caller writes it again once the
    recorder has closed)."""
    path = Path(folder) / TRIAL_JSON
    info = json.loads(path.read_text())
    for entry in reversed(info.get('starts', [])):
        if entry.get('kind') == 'resume' and entry.get('first_part') == first_part:
            if entry.get('gap') == gap:
                return
            entry['gap'] = gap
            _write_json_atomic(path, info)
            return


def _refuse(where, what: str):
    raise ResumeError(f'{where}: {what}')


def _hours(duration_s):
    return None if duration_s is None else round(duration_s / 3600.0, 6)


def read_trial_json(folder: Path) -> dict:
    if not folder.is_dir():
        _refuse(folder, 'not a trial folder (a file, not a directory: give the folder that '
                'holds trial.json and the bag parts)' if folder.exists()
                else 'not a trial folder (no such directory)')
    path = folder / TRIAL_JSON
    if not path.is_file():
        _refuse(folder, f'not a trial folder (no {TRIAL_JSON})')
    try:
        info = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        _refuse(path, f'unreadable: {exc}')
    if not isinstance(info, dict):
        _refuse(path, 'not a JSON object')
    version = info.get('trial_json_version', 1)
    if not isinstance(version, int) or version > TRIAL_JSON_VERSION:
        _refuse(path, f'trial_json_version {version!r} is newer than this software reads '
                f'({TRIAL_JSON_VERSION}): resume with the software that started the trial')
    return info


def spec_of(info: dict, path: Path) -> ChamberSpec:
    names = {f.name for f in fields(ChamberSpec)}
    try:
        # from_json: a field an older trial.json lacks takes the value its trial ran with
        return ChamberSpec.from_json({k: v for k, v in info.items() if k in names}, str(path))
    except (TypeError, ValueError, PeltierChamberError) as exc:
        _refuse(path, f'not a trial specification: {exc}')


def known_unclosed(info: dict) -> set[str]:
    """The parts an earlier resume of the trial found unclosed (trial.json's starts): the
    part open when the trial was killed before, which the resume continued after (its samples
    simulated again, or on hardware the gap)."""
    return {name for st in info.get('starts', []) if isinstance(st, dict)
            for name in st.get('unclosed_parts', []) if isinstance(name, str)}


def _parts(folder: Path, known: set[str] = frozenset()) -> tuple[list[Path], list[Path], int]:
    parts = sorted(p for p in folder.glob('part_*') if p.is_dir())
    if not parts:
        _refuse(folder, 'no bag part (part_0000/ ...) to resume from')
    complete, unclosed = [], []
    for i, p in enumerate(parts):
        if (p / 'metadata.yaml').is_file():
            complete.append(p)
        elif i == len(parts) - 1 or p.name in known:
            unclosed.append(p)            # open when the trial stopped (this time or before)
        else:
            _refuse(p, 'no metadata.yaml, and it is not the last part: a damaged part '
                    '(only the part open when the trial stopped may be unclosed)')
    if not complete:
        _refuse(folder, 'no complete bag part (every part lacks its metadata.yaml)')
    last = max(int(p.name.split('_')[1]) for p in parts)
    return complete, unclosed, last + 1


def _values(status) -> dict:
    return {kv.key: kv.value for kv in status.values}


class _Replay:
    """The plant of the trial, from its initial state, driven by the recorded duties (the
    ``output`` of each ``face_loop/state``, stamped with its sample) in sample order: the true
    state at any sample, hidden states included. The newest ``HOLD`` duties are held back (the
    resume sample is known only at the end of the scan)."""

    HOLD = 64

    def __init__(self, spec: ChamberSpec) -> None:
        from ..core.chamber_sim import ChamberSim
        self.sim = ChamberSim(spec.plant, dt_s=spec.dt_s, ambient_c=spec.ambient_c,
                              seed=spec.seed, initial_air_c=spec.initial_air_c,
                              plant_overrides={'load_mass_kg': spec.load_kg}
                              if spec.load_kg else None)
        self.next_k = 0                 # the plant is at this sample
        self.missing = 0                # samples without a recorded duty: 0 applied
        self.held: deque = deque()
        self.marks: dict[int, tuple] = {}   # k -> (air, face) at every 256th sample, bounded
        self.recent: deque = deque(maxlen=8192)   # (k, duty) for the fallback replay

    def add(self, k: int, duty: float) -> None:
        if k < self.next_k:
            return                      # already applied (a sample recorded twice)
        if self.held and k <= self.held[-1][0]:
            if all(h[0] != k for h in self.held):       # late, out of order: in its place
                items = sorted(list(self.held) + [(k, duty)])
                self.held = deque(items)
            return
        self.held.append((k, duty))
        self.recent.append((k, duty))
        while len(self.held) > self.HOLD:
            self._step(*self.held.popleft())

    def _step(self, k: int, duty: float) -> None:
        from ..core.control.duty import safe_duty
        if k < self.next_k:
            return
        plant = self.sim.plant
        while self.next_k < k:          # a gap: plant_sim applied 0 (duty timeout)
            self._mark()
            plant.step(0.0)
            self.next_k += 1
            self.missing += 1
        self._mark()
        plant.step(safe_duty(duty))
        self.next_k += 1

    def _mark(self) -> None:
        if self.next_k % PLANT_DIAG_EVERY == 0:
            p = self.sim.plant
            self.marks[self.next_k] = (float(p.air_c), float(p.face_c))
            if len(self.marks) > 256:
                del self.marks[min(self.marks)]

    def advance_to(self, k_r: int) -> None:
        """Apply every held duty of the samples before ``k_r`` (then the plant is at k_r)."""
        for k, d in self.held:
            if k < k_r:
                self._step(k, d)
        self.held.clear()
        while self.next_k < k_r:            # trailing samples without a duty
            self._mark()
            self.sim.plant.step(0.0)
            self.next_k += 1
            self.missing += 1


def _scan(parts: list[Path], spec: ChamberSpec):
    """One pass over the complete parts, in time order: the metrics of the aligned samples
    (each part checked to read to its end), the last aligned sample, the plant replayed on the
    recorded duties, and the nodes' last diagnostics."""
    from rosbags.highlevel import AnyReader
    from ..recording.bag import make_typestore
    ns = spec.namespace.rstrip('/')
    state_topic = f'{ns}/face_loop/state'
    start_topic = f'{ns}/profile_start'
    topics = {f'{ns}/{n}' for n in STAMPED} | {state_topic, start_topic, '/diagnostics'}
    dt = spec.dt_s
    store = make_typestore()
    pending: dict[int, list] = {}
    metrics = StreamingMetrics()
    tail = deque()
    last_aligned = -1
    last_duty = -1
    replay = _Replay(spec) if spec.plant != 'hardware' else None   # the device was the plant
    plant_diags, player_diags = [], []
    index = {f'{ns}/{n}': i for i, n in enumerate(STAMPED)}
    # a pre-conditioned trial: the chamber time its profile started (the player's latched
    # profile_start); the samples before it are the pre-conditioning, not in the metrics
    scored = _ProfilePart(spec.precondition)
    for part in parts:                       # each part opens on its own
        try:
            with AnyReader([part], default_typestore=store):
                pass
        except Exception as exc:  # noqa: BLE001 - any reader failure is a damaged part
            _refuse(part, f'damaged part (it does not open: {type(exc).__name__}: {exc})')
    # one pass in time order over every part (a sample's messages can straddle two parts)
    for part in [parts]:
        try:
            with AnyReader(part, default_typestore=store) as reader:
                conns = [c for c in reader.connections if c.topic in topics]
                for conn, t_ns, raw in reader.messages(connections=conns):
                    msg = reader.deserialize(raw, conn.msgtype)
                    topic = conn.topic
                    if topic == start_topic:
                        scored.set_start(float(msg.data))
                        continue
                    if topic == '/diagnostics':
                        for st in msg.status:
                            if st.name == f'{ns}/plant_sim':
                                plant_diags.append(_values(st))
                            elif st.name == f'{ns}/reference_player':
                                v = _values(st)
                                v['_t_s'] = msg.header.stamp.sec + msg.header.stamp.nanosec / 1e9
                                player_diags.append(v)
                        continue
                    k = int(round((msg.header.stamp.sec + msg.header.stamp.nanosec / 1e9) / dt))
                    if topic == state_topic:
                        if replay is not None:
                            replay.add(k, float(msg.output))
                        last_duty = max(last_duty, k)
                        continue
                    row = pending.setdefault(k, [None] * 4)
                    row[index[topic]] = float(msg.temperature)
                    if None not in row:
                        del pending[k]
                        t_k = msg.header.stamp.sec + msg.header.stamp.nanosec / 1e9
                        tail.append((k, row[0], row[1], t_k))
                        if len(tail) > 64:            # held back: k_r may fall among them
                            scored.add(metrics, tail.popleft())
                        last_aligned = max(last_aligned, k)
                    if len(pending) > 8192:          # a topic that dropped out: bounded
                        for old in sorted(pending)[:4096]:
                            del pending[old]
        except PeltierChamberError:
            raise
        except Exception as exc:  # noqa: BLE001 - any reader failure is a damaged part
            _refuse(parts[0].parent, f'damaged part (the parts do not read to their end: '
                    f'{type(exc).__name__}: {exc})')
    return (metrics, tail, min(last_aligned, last_duty), replay, plant_diags, player_diags,
            scored)


class _ProfilePart:
    """Which aligned samples a resume's whole-trial metrics take: every one, or for a
    pre-conditioned trial those from the profile's start on (the others are counted)."""

    def __init__(self, precondition: bool) -> None:
        self.precondition = precondition
        self.start_s: float | None = None
        self.pre_samples = 0

    def set_start(self, t_s: float) -> None:
        # the player publishes profile_start in every trial: it splits only a pre-conditioned
        # one (and the first is the start: a resume publishes it again)
        if self.precondition and self.start_s is None and math.isfinite(t_s):
            self.start_s = t_s

    def add(self, metrics: StreamingMetrics, sample) -> None:
        """``sample``: (k, reference, air, t_s), as the scan holds it."""
        if self.precondition and (self.start_s is None or sample[3] < self.start_s):
            self.pre_samples += 1
        else:
            metrics.add(sample[1], sample[2])


def _profile_offset(player_diags, folder: Path, dt: float) -> float | None:
    """Chamber time of profile time 0 of the original trial's profile clock (holds included),
    from the reference player's last diagnostics (``sample_t_s`` - ``profile_time_s``: the
    clock at its last update); None when the player was pre-conditioning (the profile had not
    started); refused when the player was paused or in a manual hold."""
    for v in reversed(player_diags):
        try:
            pt, t_d, mode = float(v['profile_time_s']), v['_t_s'], v.get('mode', 'profile')
        except (KeyError, ValueError):
            continue
        if mode == 'precondition':
            return None
        if mode not in ('profile', 'complete'):
            _refuse(folder, f'the reference player was in mode {mode!r} (a pause or a manual '
                    'hold): a resume continues the profile clock of an uninterrupted '
                    'playback only')
        # the values are at most 64 published samples older than the report's stamp
        if 'sample_t_s' in v and math.isfinite(float(v['sample_t_s'])):
            return float(v['sample_t_s']) - pt
        if mode == 'profile' and not (-1.0 <= t_d - pt <= 64 * dt + 600.0):
            _refuse(folder, f'the profile clock ({pt:.0f} s at t = {t_d:.0f} s) does not run '
                    'with the chamber clock: the trial had holds, which a resume cannot '
                    'place')
        return 0.0
    return 0.0


def _utc_s(text: str) -> float:
    import calendar
    return float(calendar.timegm(time.strptime(text, '%Y-%m-%dT%H:%M:%SZ')))


def _wall_time_of(info: dict, t_s: float) -> float:
    """UTC time (s) at chamber time ``t_s``: the closing time of the part that holds it
    (trial.json's ``recording``) less the chamber time from ``t_s`` to the part's last message
    (a hardware chamber's clock runs with the wall clock); NaN when trial.json does not say."""
    best = None
    for r in info.get('recording', {}).get('parts', []):
        try:
            start, end = r['graph_start_ns'] / 1e9, r['graph_end_ns'] / 1e9
            closed = _utc_s(r['closed_utc'])
        except (KeyError, TypeError, ValueError):
            continue
        if start - 1e-6 <= t_s <= end + 1e-6:
            return closed - (end - t_s)
        if end < t_s and (best is None or end > best[0]):
            best = (end, closed)
    return best[1] + (t_s - best[0]) if best else math.nan


def plan_resume(folder, *, profile: str | None = None, controller_set: str | None = None,
                plant: str | None = None, now_utc_s: float | None = None,
                given: dict | None = None) -> ResumePlan:
    """Check a trial folder and plan its resume (see the module docstring); ``profile``,
    ``controller_set``, ``plant``: what the resuming command asked for (None: not given),
    refused when it differs from the original; ``given``: more of the trial's fields the
    command set, ``{field: (option, value)}`` (``{'ambient_c': ('--ambient', 25.0)}``), each
    refused the same way. ``now_utc_s``: the wall time of the resume (hardware: where the
    profile clock is now; default: now). Nothing in the folder is changed."""
    folder = Path(folder)
    info = read_trial_json(folder)
    path = folder / TRIAL_JSON
    spec = spec_of(info, path)
    if spec.plant not in ('physical', 'fopdt', 'hardware'):
        _refuse(path, f'plant {spec.plant!r}: not a plant this software resumes (physical, '
                'fopdt, hardware)')
    hardware = spec.plant == 'hardware'
    asked = [('--profile', profile, spec.profile),
             ('--controller', controller_set, spec.controller_set), ('--plant', plant, spec.plant)]
    asked += [(option, value, getattr(spec, name)) for name, (option, value)
              in (given or {}).items()]
    for option, given, original in asked:
        if given is not None and given != original:
            same_file = option == '--profile' and original and Path(given).is_file() and \
                Path(original).is_file() and Path(given).resolve() == Path(original).resolve()
            if not same_file:
                if option.startswith('--duration-h'):      # said in hours, as it was given
                    option, given, original = '--duration-h', _hours(given), _hours(original)
                _refuse(path, f'{option} {given!r} differs from the trial\'s {original!r}: a '
                        'resume continues the same trial')
    prof = spec.profile_path
    if not Path(prof).is_file():
        _refuse(path, f'the trial\'s profile {prof} is missing')
    recorded = [s.get('profile_sha256') for s in info.get('starts', []) if
                s.get('profile_sha256')]
    if recorded and recorded[0] != profile_sha256(prof):
        _refuse(prof, 'the profile file changed since the trial started (SHA-256 differs)')
    try:
        spec = spec.resolved()
    except PeltierChamberError as exc:
        _refuse(prof, str(exc))
    complete, unclosed, next_part = _parts(folder, known_unclosed(info))
    metrics, tail, last, replay, plant_diags, player_diags, scored = _scan(complete, spec)
    if last < 0:
        _refuse(folder, 'the complete parts hold no whole sample (air, face, reference, face '
                'reference, duty) to resume from')
    k_r = last + 1
    dt = spec.dt_s
    # where the player's last diagnostics place the profile clock (holds and pauses included);
    # a pre-conditioned trial whose player last said pre-conditioning but whose profile_start
    # is recorded started its profile just then
    offset = _profile_offset(player_diags, folder, dt)
    if offset is None:
        offset = scored.start_s
    if hardware:
        plan = _plan_hardware(folder, spec, info, complete, tail, last, offset, now_utc_s)
    else:
        # the profile's samples done (a pre-conditioned trial's chamber samples less its
        # pre-conditioning)
        if offset is not None and k_r - int(round(offset / dt)) >= spec.samples:
            _refuse(folder, f'nothing to resume: the trial is complete ({spec.samples} '
                    'samples)')
        plan = _plan_simulated(folder, spec, k_r, replay, plant_diags, offset)
    for sample in tail:                      # the last aligned samples, before k_r only
        if sample[0] < plan.first_sample:
            scored.add(metrics, sample)
    plan.precondition_samples = scored.pre_samples
    plan.next_part = next_part
    plan.complete_parts = [p.name for p in complete]
    plan.unclosed_parts = [p.name for p in unclosed]
    plan.previous = metrics
    plan.info = info
    return plan


def _plan_simulated(folder: Path, spec: ChamberSpec, k_r: int, replay: '_Replay',
                    plant_diags: list, offset: float | None) -> ResumePlan:
    """The plant at k_r: replayed from its initial state on every recorded duty, checked
    against plant_sim's true-state reports (every 256 samples on /diagnostics)."""
    reports = []
    for v in plant_diags:
        try:
            reports.append((int(v['sample']), float(v['air_true_c']), float(v['face_true_c'])))
        except (KeyError, ValueError):
            continue
    reports = [r for r in reports if r[0] <= k_r - 1 and math.isfinite(r[1])
               and math.isfinite(r[2])]
    if not reports:
        _refuse(folder, 'no plant_sim state report (/diagnostics air_true_c, face_true_c) in '
                f'the complete parts before sample {k_r}')
    recent = list(replay.recent)
    replay.advance_to(k_r)
    checked = [(k, abs(replay.marks[k][0] - a), abs(replay.marks[k][1] - f))
               for k, a, f in reports if k in replay.marks]
    k_d, air_d, face_d = max(reports)
    # the reports print 6 significant digits
    if checked and max(max(c[1], c[2]) for c in checked) <= 0.002:
        source = 'replay'
        plant = replay.sim.plant
        deviation = max(max(c[1], c[2]) for c in checked)
    else:
        # the replay disagrees with the plant's own reports (a run-time change the bag does not
        # hold: ambient_c, door_open, a fault): reset to the last report, replay from there
        source = 'report'
        deviation = max((max(c[1], c[2]) for c in checked), default=math.nan)
        from ..core.control.duty import safe_duty
        plant = _Replay(spec).sim.plant
        plant.reset(float(spec.ambient_c), face_c=face_d, air_c=air_d)
        duties = {k: d for k, d in recent}
        if not all(k in duties for k in range(k_d, k_r)) and k_r - k_d > 0:
            _refuse(folder, f'the recorded duties of samples {k_d} to {k_r - 1} are incomplete: '
                    'cannot rebuild the plant state')
        for k in range(k_d, k_r):
            plant.step(safe_duty(duties[k]))
    t_r = k_r * spec.dt_s
    return ResumePlan(folder, replace(spec, bag=''), k_r, k_d, float(plant.air_c),
                      float(plant.face_c), plant, source, deviation,
                      math.nan if offset is None else max(t_r - offset, 0.0),
                      0, [], [], missing_duties=replay.missing, chamber_time_s=t_r)


def _plan_hardware(folder: Path, spec: ChamberSpec, info: dict, complete: list, tail,
                   last: int, offset: float | None, now_utc_s: float | None) -> ResumePlan:
    """Hardware: the device is the plant (it restarts from the zero duty its watchdog applied
    while the host was down); the profile clock continues at the planned wall-clock position,
    from the last whole sample in the complete parts: profile time there + the time since.
    ``offset`` None (it stopped while pre-conditioning): it pre-conditions again."""
    # the last sample whose stamped topics are all recorded (its duty need not be: nothing
    # is replayed on hardware)
    if not tail:
        _refuse(folder, 'the complete parts hold no whole sample to resume from')
    last, t_last = max((k, t) for k, _, _, t in tail)
    wall = _wall_time_of(info, t_last)
    if offset is None:
        # stopped while it pre-conditioned (its profile had not started): the chamber is
        # brought to the first reference again from where it is now, then the whole profile
        # plays (profile time NaN: the player's fresh start), as a simulated resume does
        return ResumePlan(folder, replace(spec, bag=''), last + 1, last, math.nan, math.nan,
                          None, 'device', math.nan, math.nan, 0, [], [],
                          chamber_time_s=t_last, wall_time_s=wall, hardware=True)
    pt_last = t_last - offset
    duration = float(spec.duration_s)
    if pt_last >= duration:
        _refuse(folder, f'nothing to resume: the trial is complete (profile time '
                f'{pt_last / 3600:.2f} h of {duration / 3600:.2f} h)')
    now = time.time() if now_utc_s is None else now_utc_s
    if math.isfinite(wall) and pt_last + (now - wall) >= duration:
        _refuse(folder, f'nothing to resume: the trace ended while the host was down (profile '
                f'time {pt_last / 3600:.2f} h at the last sample, {(now - wall) / 3600:.2f} h '
                f'ago, of {duration / 3600:.2f} h)')
    return ResumePlan(folder, replace(spec, bag=''), last + 1, last, math.nan, math.nan, None,
                      'device', math.nan, pt_last, 0, [], [], chamber_time_s=t_last,
                      wall_time_s=wall, hardware=True)
