"""``peltier-chamber step-test``: the identification experiment (simulated plant or the chamber's ESP32)."""
from __future__ import annotations

import sys


NAME = 'step-test'
HELP = ('the identification experiment (simulated plant or '
                        'the chamber\'s ESP32)')


def add_arguments(p) -> None:
    p.add_argument('--out', required=True, help='CSV to write (time_s,duty,face_c,air_c)')
    p.add_argument('--direction', choices=['heating', 'cooling'], default='heating',
                    help='heating: duty -A -> +A; cooling: +A -> -A (the paper: A = 100 %%)')
    p.add_argument('--amplitude', type=float, default=1.0)
    p.add_argument('--plant', default='physical', choices=['physical', 'fopdt', 'hardware'],
                    help='hardware: the chamber on --port, through the serial link')
    p.add_argument('--port', default='', help='serial device of the ESP32 (--plant hardware)')
    p.add_argument('--watchdog-ms', type=int, default=500,
                    help='device watchdog (--plant hardware), ms of device time')
    p.add_argument('--heartbeat-s', type=float, default=0.1,
                    help='command repetition (--plant hardware), s of wall time')
    p.add_argument('--duty-from', type=float, help='duty before the step (overrides '
                    '--direction/--amplitude)')
    p.add_argument('--duty-to', type=float, help='duty after the step')
    p.add_argument('--face-sensor', choices=['ntc', 'generic'], default='ntc',
                    help='ntc: the chamber\'s NTC + ADC model; generic: 0.25 °C noise, no window')
    p.add_argument('--bag', help='also write the step test as a rosbag2 bag (identify reads it)')
    p.add_argument('--settle-h', type=float, default=6.0)
    p.add_argument('--record-h', type=float, default=3.0)
    p.add_argument('--ambient', type=float, default=20.0)
    p.add_argument('--seed', type=int, default=0)


def run(args) -> int:
    import numpy as np
    from ..core.errors import ConfigError
    from ..core.tuning.identification import step_test_on_plant
    a, b = (-1.0, 1.0) if args.direction == 'heating' else (1.0, -1.0)
    a, b = a * args.amplitude, b * args.amplitude
    a = a if args.duty_from is None else args.duty_from
    b = b if args.duty_to is None else args.duty_to
    for name, v in (('--duty-from', a), ('--duty-to', b)):
        if not -1.0 <= v <= 1.0:
            raise ConfigError(f'{name} {v}: a duty is in [-1, 1]')
    if args.plant == 'hardware':
        if not args.port:
            raise ConfigError('--plant hardware needs --port DEV (the ESP32\'s serial device)')
        if not 100 <= args.watchdog_ms <= 2000:
            raise ConfigError(f'--watchdog-ms {args.watchdog_ms}: the device accepts 100-2000 ms')
        # the device stops at its 65 °C face limit (what its NTCs can read): a step that the
        # identified model says would pass it ends in a device fault, not in a step response
        from ..core.config import load_models
        face_max_c = args.ambient + load_models()['G_Dh'].gain * max(a, b, 0.0)
        if face_max_c > 65.0:
            raise ConfigError(f'--duty-to/--amplitude: heating at duty {max(a, b):.2f} drives '
                              f'the face to about {face_max_c:.0f} °C (Table 5), past the '
                              'device\'s 65 °C face limit; use --amplitude 0.3 or less')
        from ..link.device_plant import DevicePlant
        plant = DevicePlant(args.port, watchdog_ms=args.watchdog_ms,
                            heartbeat_s=args.heartbeat_s)
        sensors = {}
        what = f'the chamber on {args.port}'
    else:
        from ..core.engine import make_plant
        from ..core.plant.sensors import AIR_SHTC3, FACE_NTC, SensorParams, make_sensor
        plant = make_plant(args.plant, 1.0, args.ambient)
        # ntc: the chamber's NTC through its divider and ADC (window about -20...70 °C);
        # generic: 0.25 °C noise, 0.05 °C steps, no window (a thermocouple logger, say)
        face_params = FACE_NTC if args.face_sensor == 'ntc' else SensorParams(0.25, 0.05)
        sensors = {'air_sensor': make_sensor(AIR_SHTC3, 2 * args.seed + 1),
                   'face_sensor': make_sensor(face_params, 2 * args.seed + 2)}
        what = f'the simulated {args.plant} plant'
    header = (f'# step test on {what}: duty {a:+.2f} -> {b:+.2f} after {args.settle_h} h '
              f'settling, ambient {args.ambient} °C, seed {args.seed}\ntime_s,duty,face_c,air_c\n')
    # rows are written as they are taken: an interrupted test keeps what it recorded
    with open(args.out, 'w') as out:
        out.write(header)

        def row(t, d, f, air):
            out.write(f'{t:.1f},{d:.4f},{f:.4f},{air:.4f}\n')
            if args.plant == 'hardware':
                out.flush()
        try:
            t, d, f, air = step_test_on_plant(plant, duty_from=a, duty_to=b,
                                              settle_s=args.settle_h * 3600,
                                              record_s=args.record_h * 3600, on_sample=row,
                                              **sensors)
        finally:
            if args.plant == 'hardware':
                plant.close()
    print(f'step-test: wrote {args.out} ({t.size} samples)')
    if args.plant != 'hardware' and args.face_sensor == 'ntc':
        from ..core.plant.sensors import FACE_NTC
        lo, hi = FACE_NTC.temperature(FACE_NTC.v_min_v), FACE_NTC.temperature(FACE_NTC.v_max_v)
        clipped = int(np.sum((f <= lo + 0.05) | (f >= hi - 0.05)))
        if clipped:
            print(f'step-test: warning: {clipped} face readings at the NTC/ADC window '
                  f'({lo:.1f} / {hi:.1f} °C): the duty -> face fit will be wrong; use a '
                  'smaller --amplitude or --face-sensor generic', file=sys.stderr)
    if args.bag:
        from ..recording.step_test_bag import write_step_test_bag
        write_step_test_bag(args.bag, t, d, f, air)
        print(f'step-test: wrote the bag {args.bag}')
    return 0
