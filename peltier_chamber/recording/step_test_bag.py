"""A step test as a rosbag2 bag: the chamber topics a hardware step test would record
(``duty``, ``cell_temperature``, ``air_temperature``), so ``identify`` reads the same data from a
simulated or a recorded experiment."""
from __future__ import annotations

import numpy as np

from ..core.errors import DataError
from .bag import RotatingBagWriter, held_at, read_messages


def write_step_test_bag(root, t_s, duty, face_c, air_c, namespace: str = '/chamber') -> None:
    w = RotatingBagWriter(root, flush_interval_s=1e9)
    ts = w.typestore
    T, H = ts.types['sensor_msgs/msg/Temperature'], ts.types['std_msgs/msg/Header']
    Time, F = ts.types['builtin_interfaces/msg/Time'], ts.types['std_msgs/msg/Float64']
    names = {'duty': 'std_msgs/msg/Float64', 'cell_temperature': 'sensor_msgs/msg/Temperature',
             'air_temperature': 'sensor_msgs/msg/Temperature'}
    for n, typ in names.items():
        w.add_topic(f'{namespace}/{n}', typ)
    try:
        for t, d, f, a in zip(t_s, duty, face_c, air_c):
            ns = int(round(t * 1e9))
            stamp = Time(sec=ns // 10**9, nanosec=ns % 10**9)
            for n, v in (('cell_temperature', f), ('air_temperature', a)):
                msg = T(header=H(stamp=stamp, frame_id=n), temperature=float(v), variance=0.0)
                w.write(f'{namespace}/{n}', ns, ts.serialize_cdr(msg, names[n]))
            w.write(f'{namespace}/duty', ns, ts.serialize_cdr(F(data=float(d)), names['duty']))
    finally:
        w.close()


def read_step_test_bag(root) -> dict[str, np.ndarray]:
    """time_s, duty, face_c, air_c from a bag (duty held from its last message, by time)."""
    temps = {'cell_temperature': {}, 'air_temperature': {}}
    duty = []
    for topic, t_ns, msg in read_messages(root):
        name = topic.rsplit('/', 1)[-1]
        if name in temps:
            st = msg.header.stamp
            temps[name][st.sec * 10**9 + st.nanosec] = msg.temperature
        elif name == 'duty':
            duty.append((t_ns, msg.data))
    missing = [n for n, tab in temps.items() if not tab] + ([] if duty else ['duty'])
    if missing:
        raise DataError(f'bag {root}: no messages on {missing} (a step test needs duty, '
                        'cell_temperature and air_temperature)')
    keys = sorted(set(temps['cell_temperature']) & set(temps['air_temperature']))
    held = held_at(np.array(keys), [t for t, _ in duty], [v for _, v in duty])
    return {'time_s': np.array(keys, dtype=float) / 1e9, 'duty': held,
            'face_c': np.array([temps['cell_temperature'][k] for k in keys]),
            'air_c': np.array([temps['air_temperature'][k] for k in keys])}
