#!/usr/bin/env python3
"""Write the virtual ESP32's plant constants (a C header) from config/models.yaml (Table 5).

    python3 tools/gen_plant_model.py ../config/models.yaml build/plant_model.h

The header is made by the firmware build, so the virtual ESP32 runs the model the rest of the
project uses; test/link/test_virtual_device.py checks that the constants equal the YAML.
"""
import sys

try:
    import yaml
except ImportError:
    sys.exit('gen_plant_model.py: PyYAML is missing (make PYTHON=<the project venv python>)')

# C name -> (model, field, factor to SI seconds)
FIELDS = {
    'PLANT_OMEGA_HEAT': ('G_Dh', 'gain', 1.0),
    'PLANT_TAU_HEAT_S': ('G_Dh', 'tau_min', 60.0),
    'PLANT_L_HEAT_S': ('G_Dh', 'dead_time_min', 60.0),
    'PLANT_OMEGA_COOL': ('G_Dc', 'gain', 1.0),
    'PLANT_TAU_COOL_S': ('G_Dc', 'tau_min', 60.0),
    'PLANT_L_COOL_S': ('G_Dc', 'dead_time_min', 60.0),
    'PLANT_GAMMA': ('G_T', 'gain', 1.0),
    'PLANT_TAU_AIR_S': ('G_T', 'tau_min', 60.0),
    'PLANT_L_AIR_S': ('G_T', 'dead_time_min', 60.0),
}


def models(path):
    with open(path, encoding='utf-8') as f:
        doc = yaml.safe_load(f)
    try:
        return doc['/**']['ros__parameters']['models']
    except (KeyError, TypeError):
        sys.exit(f'{path}: no /**/ros__parameters/models mapping')


def header(path):
    m = models(path)
    lines = ['/* Generated from config/models.yaml by firmware/tools/gen_plant_model.py: do not '
             'edit. */', '#ifndef PLANT_MODEL_H', '#define PLANT_MODEL_H']
    for name, (model, field, factor) in FIELDS.items():
        try:
            value = float(m[model][field])
        except (KeyError, TypeError, ValueError):
            sys.exit(f'{path}: models.{model}.{field}: a number is required')
        if not value > 0:
            sys.exit(f'{path}: models.{model}.{field} = {value!r}: must be > 0')
        lines.append(f'#define {name} ({value!r} * {factor!r})')
    lines.append('#endif')
    return '\n'.join(lines) + '\n'


if __name__ == '__main__':
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    text = header(sys.argv[1])
    with open(sys.argv[2], 'w', encoding='utf-8') as f:
        f.write(text)
