"""The report's ``index.html``: the trial, whether it is whole, the metrics with units, the
figures and, for a figure left out, why."""
from __future__ import annotations

import html
import math

# key -> (what, unit); the order of the table
ROWS = {
    'mae': ('MAE, eq. (27)', '°C'), 'medae': ('MedAE, eq. (28)', '°C'),
    'mse': ('MSE, eq. (29)', '°C²'), 'rmse': ('RMSE, eq. (30)', '°C'),
    'bias': ('Bias (air − reference), eq. (31)', '°C'), 'sd': ('SD, eq. (32)', '°C'),
    'r2': ('R², eq. (33)', '–'),
    'ise': ('ISE, eq. (23)', '°C²·min'), 'iae': ('IAE, eq. (24)', '°C·min'),
    'itae': ('ITAE, eq. (25)', '°C·min²'), 'tv': ('TV of the duty, eq. (26)', '% duty'),
    'cumulative_abs_duty_h': ('cumulative |duty| (energy proxy)', 'h at full duty'),
    'electrical_energy_wh': ('electrical energy of the modules', 'Wh'),
    'duration_h': ('duration', 'h'), 'sample_time_s': ('sample time', 's'),
    'samples': ('samples with reference and air', ''),
    'invalid_samples': ('of which non-finite (left out)', ''),
    'expected_samples': ('samples on the grid, first to last, outside gaps', ''),
    'gap_missing_samples': ('samples in the gaps of resumes (not in the metrics)', ''),
}


def _fmt(v) -> str:
    if isinstance(v, bool):
        return 'yes' if v else 'no'
    if isinstance(v, int):
        return f'{v:,}'
    if isinstance(v, float):
        return f'{v:.6g}' if math.isfinite(v) else 'n/a'
    return html.escape(str(v))


def write_page(out, bag, scan, m: dict, title: str, figs, notes, *, csv: bool = True) -> None:
    esc = html.escape
    rows = ''.join(f'<tr><td>{esc(what)}</td><td class="n">{_fmt(m[k])}</td>'
                   f'<td>{esc(unit)}</td></tr>' for k, (what, unit) in ROWS.items() if k in m)
    for key, what in (('regression_air_on_reference', 'air on reference'),
                      ('regression_face_on_air', 'face on air')):
        fit = m[key]
        rows += (f'<tr><td>regression {what}: slope / intercept / R²</td><td class="n">'
                 f'{_fmt(fit["slope"])} / {_fmt(fit["intercept"])} / {_fmt(fit["r2"])}</td>'
                 f'<td>– / °C / –</td></tr>')
    if m['partial']:
        status = ('<p class="warn"><b>Partial trial.</b> ' +
                  ' '.join(esc(r[0].upper() + r[1:]) + '.' for r in m['partial_reasons']) +
                  '</p>')
    else:
        status = '<p>Complete trial: it reported its end, every part was closed.</p>'
    if m.get('resumes'):
        status += ('<p>Resumed ' + ', '.join(
            f'at sample {r["first_sample"]:,} ({esc(str(r["wall_time_utc"] or "time unknown"))})'
            if isinstance(r['first_sample'], int) else 'once (sample unknown)'
            for r in m['resumes']) + ' (trial.json starts; docs/resume.md).</p>')
    pc = m.get('precondition')
    if pc:
        status += (f'<p>Pre-conditioned for {pc["duration_s"] / 3600:.2f} h '
                   f'({pc["samples"]:,} samples) before the profile started: shown in the '
                   'figures, not in the metrics (docs/node_graph.md, "Pre-conditioning").</p>')
    miss = ', '.join(f'{esc(k)} {v:,}' for k, v in m['missing_samples'].items() if v)
    status += (f'<p>Samples missing against the {m["expected_samples"]:,}-sample grid: '
               f'{miss}.</p>' if miss else '<p>No topic is missing a sample.</p>')
    imgs = ''.join(f'<figure><img src="{n}" alt="{esc(c)}"><figcaption>{esc(c)}</figcaption>'
                   f'</figure>' for n, c in figs)
    imgs += ''.join(f'<p>{esc(n)}</p>' for n in notes)
    link = '<p><a href="series.csv">every aligned sample (CSV, °C)</a></p>' if csv else ''
    (out / 'index.html').write_text(
        '<!doctype html><html><head><meta charset="utf-8"><title>Trial report</title>'
        '<style>body{font-family:sans-serif;max-width:1200px;margin:auto}img{max-width:100%}'
        'td{padding:2px 12px}td.n{text-align:right}.warn{background:#fde8e8;padding:6px}'
        '</style></head><body><h1>Trial report</h1>'
        f'<p>{esc(title)}<br>bag: {esc(str(bag))} ({m["parts"]} part(s)), '
        f'{m["samples"]:,} samples over {m["duration_h"]:.2f} h</p>{status}'
        f'<h2>Metrics</h2><table><tr><th>metric</th><th>value</th><th>unit</th></tr>{rows}'
        f'</table>{link}<h2>Figures</h2>{imgs}</body></html>\n')
