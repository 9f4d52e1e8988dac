"""What the subcommands share: the bundled default profile, JSON output, metric labels."""
from __future__ import annotations

import json
from pathlib import Path

METRIC_LABELS = (('mae', 'MAE', '°C'), ('medae', 'MedAE', '°C'), ('mse', 'MSE', '°C²'),
                 ('rmse', 'RMSE', '°C'), ('bias', 'Bias', '°C'), ('sd', 'SD', '°C'),
                 ('r2', 'R²', ''))


def default_profile() -> Path:
    from ..core.config import config_dir
    return config_dir() / 'profiles' / 'cold_chain_24h.csv'


def write_json(obj, target) -> None:
    """Print ``obj`` as JSON (``target`` None or ``-``) or write it to the file ``target``."""
    text = json.dumps(obj, indent=2, sort_keys=False)
    if target in (None, '-'):
        print(text)
    else:
        Path(target).write_text(text + '\n')
