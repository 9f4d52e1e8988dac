"""The rotating bag writer: splits never lose or duplicate, parts are complete, bad paths
refused, a trial folder continued."""
import numpy as np
import pytest

from peltier_chamber.recording.bag import (RecordingError, RotatingBagWriter, complete_parts,
                                           make_typestore, read_messages)


def temperature(store, t_ns, value):
    T = store.types['sensor_msgs/msg/Temperature']
    H = store.types['std_msgs/msg/Header']
    Time = store.types['builtin_interfaces/msg/Time']
    msg = T(header=H(stamp=Time(sec=t_ns // 10**9, nanosec=t_ns % 10**9), frame_id='x'),
            temperature=value, variance=0.0)
    return store.serialize_cdr(msg, 'sensor_msgs/msg/Temperature')


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_rotation_by_graph_time_and_wall_time_keeps_every_message_once(tmp_path, storage):
    wall = [0.0]
    store = make_typestore()
    w = RotatingBagWriter(tmp_path / 'bag', storage=storage, typestore=store,
                          split_duration_s=100.0, flush_interval_s=30.0,
                          wall_clock=lambda: wall[0])
    w.add_topic('/c/air_temperature', 'sensor_msgs/msg/Temperature')
    values = np.round(np.sin(np.arange(1000) / 50.0), 6)
    for k, v in enumerate(values):
        wall[0] = 0.1 * k                                    # 30 s of wall every 300 samples
        w.write('/c/air_temperature', k * 10**9, temperature(store, k * 10**9, float(v)))
    w.close()
    parts = complete_parts(tmp_path / 'bag')
    assert len(parts) == 10                                   # 100 s of graph time each
    got = [(t, m.temperature) for _, t, m in read_messages(tmp_path / 'bag')]
    assert [t for t, _ in got] == [k * 10**9 for k in range(1000)]
    assert [v for _, v in got] == list(values)


def test_wall_time_flush_closes_parts(tmp_path):
    wall = [0.0]
    store = make_typestore()
    w = RotatingBagWriter(tmp_path / 'bag', typestore=store, flush_interval_s=60.0,
                          wall_clock=lambda: wall[0])
    w.add_topic('/c/reference', 'sensor_msgs/msg/Temperature')
    for k in range(10):
        wall[0] = 25.0 * k                                    # a slow real-time trial
        w.write('/c/reference', k * 10**9, temperature(store, k * 10**9, 4.0))
    # a hard kill now: the open part has no metadata, the closed ones are readable
    assert len(complete_parts(tmp_path / 'bag')) == 3
    assert sum(1 for _ in read_messages(tmp_path / 'bag')) == 9
    w.close()
    assert sum(1 for _ in read_messages(tmp_path / 'bag')) == 10


def test_batches_split_by_graph_time_and_size_keep_every_message_once(tmp_path):
    """Batches as a recorder's drain gives them (topic by topic, each in time order): a split
    inside a batch still puts every earlier message in the earlier part."""
    store = make_typestore()
    w = RotatingBagWriter(tmp_path / 'bag', typestore=store, split_duration_s=15000.0,
                          split_size_mb=1.0)
    w.add_topic('/c/air_temperature', 'sensor_msgs/msg/Temperature')
    w.add_topic('/c/reference', 'sensor_msgs/msg/Temperature')
    n = 40000
    for k0 in range(0, n, 125):
        ks = range(k0, min(k0 + 125, n))
        w.write_batch([(k * 10**9, '/c/air_temperature', temperature(store, k * 10**9, k / 8))
                       for k in ks]
                      + [(k * 10**9, '/c/reference', temperature(store, k * 10**9, -k / 8))
                         for k in ks])
    w.close()
    parts = complete_parts(tmp_path / 'bag')
    sizes = [sum(f.stat().st_size for f in p.iterdir()) / 2**20 for p in parts]
    # graph time alone would give 3 parts; the 1 MiB limit more, each overshooting by at most
    # the writer's unflushed chunk and 4,096 messages
    assert len(parts) >= 4 and max(sizes) < 1.5
    assert w.messages == 2 * n
    assert w.topics['/c/reference'].count == n
    spans = []
    for part in parts:
        ts = [t for _, t, _ in read_messages(part)]
        spans.append((min(ts), max(ts)))
    assert all(a[1] < b[0] for a, b in zip(spans, spans[1:]))     # parts do not overlap
    got = [(topic, t, m.temperature) for topic, t, m in read_messages(tmp_path / 'bag')]
    air = [(t, v) for topic, t, v in got if topic == '/c/air_temperature']
    assert air == [(k * 10**9, k / 8) for k in range(n)]     # each once, in order
    assert len(got) == 2 * n


def test_unwritable_or_used_path_is_refused(tmp_path):
    used = tmp_path / 'used'
    used.mkdir()
    (used / 'x').write_text('data')
    with pytest.raises(RecordingError, match='not empty'):
        RotatingBagWriter(used)
    ro = tmp_path / 'ro'
    ro.mkdir()
    ro.chmod(0o500)
    try:
        import os
        if os.geteuid() != 0:   # root ignores directory permissions
            with pytest.raises(RecordingError, match='cannot write'):
                RotatingBagWriter(ro / 'bag')
    finally:
        ro.chmod(0o700)
    with pytest.raises(RecordingError, match='cannot write'):
        RotatingBagWriter('/proc/peltier-bag')
    with pytest.raises(RecordingError, match='no complete rosbag2 bag'):
        complete_parts(tmp_path)


def test_append_continues_after_the_last_part_and_keeps_the_earlier_records(tmp_path):
    import json
    store = make_typestore()
    root = tmp_path / 'bag'
    w = RotatingBagWriter(root, typestore=store)
    w.add_topic('/c/reference', 'sensor_msgs/msg/Temperature')
    for k in range(3):
        w.write('/c/reference', k * 10**9, temperature(store, k * 10**9, 4.0))
        w.rotate((k + 1) * 10**9)
    w.close()
    (root / 'part_0003').rename(root / 'part_0007')       # a gap in the numbering: still after
    with pytest.raises(RecordingError, match='not empty'):
        RotatingBagWriter(root, typestore=store)
    w2 = RotatingBagWriter(root, typestore=store, append=True)
    w2.add_topic('/c/reference', 'sensor_msgs/msg/Temperature')
    w2.write('/c/reference', 10 * 10**9, temperature(store, 10 * 10**9, 5.0))
    w2.close()
    assert [p.name for p in w2.parts] == ['part_0008']
    rec = json.loads((root / 'trial.json').read_text())['recording']
    assert [r['part'] for r in rec['parts']] == ['part_0000', 'part_0001', 'part_0002',
                                                 'part_0003', 'part_0008']
    assert rec['parts'][-1]['graph_start_ns'] == 10 * 10**9 and rec['closed']
    w2.close()                                            # idempotent
    with pytest.raises(RecordingError, match='after it was closed'):
        w2.write('/c/reference', 11 * 10**9, temperature(store, 11 * 10**9, 5.0))
