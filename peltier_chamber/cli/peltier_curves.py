"""``peltier-chamber peltier-curves``: Figure 2: TEC1-12708 heat flows and COP."""
from __future__ import annotations

from pathlib import Path


NAME = 'peltier-curves'
HELP = ('Figure 2: TEC1-12708 heat flows and COP')


def add_arguments(p) -> None:
    p.add_argument('--out', required=True)
    p.add_argument('--t-hot-k', type=float, default=298.0)


def run(args) -> int:
    """The data and plot of the paper's Figure 2 for the TEC1-12708 (eqs 1-11)."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    import numpy as np
    from ..core.plant.peltier import TEC1_12708, TecModule, figure2_curves
    m = TecModule.from_datasheet(**TEC1_12708)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    c = figure2_curves(m, t_hot_k=args.t_hot_k)
    i, d = c['current_a'], c['delta_t_k']
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    for j, dt in enumerate(d):
        axes[0].plot(i, c['q_c_w'][j], label=f'ΔT {dt:.0f} K')
        axes[1].plot(i, c['q_h_w'][j], label=f'ΔT {dt:.0f} K')
        axes[2].plot(i, np.where(c['cop_c'][j] > 0, c['cop_c'][j], np.nan), label=f'ΔT {dt:.0f} K')
    for ax, what in zip(axes, ('Q_c, heat absorbed (W)', 'Q_h, heat released (W)', 'COP_c')):
        ax.set(xlabel='current (A)', ylabel=what)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(f'TEC1-12708 (R {m.r_ohm:.3f} Ω, K {m.k_w_per_k:.3f} W/K, S {m.s_v_per_k:.4f} '
                 f'V/K), hot side {args.t_hot_k:.0f} K: eqs (2)-(5)')
    fig.tight_layout()
    fig.savefig(out / 'figure2.png', dpi=110)
    plt.close(fig)
    rows = [(dt, a, qc, qh, cop) for j, dt in enumerate(d)
            for a, qc, qh, cop in zip(i, c['q_c_w'][j], c['q_h_w'][j], c['cop_c'][j])]
    np.savetxt(out / 'figure2.csv', np.array(rows), delimiter=',', comments='', fmt='%.6g',
               header='delta_t_k,current_a,q_c_w,q_h_w,cop_c')
    print(f'peltier-curves: {out}/figure2.png, {out}/figure2.csv')
    return 0
