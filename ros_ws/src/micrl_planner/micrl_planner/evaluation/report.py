"""The report of an evaluation: Table 1's drone row in Markdown, the plots, the CI gate."""

from __future__ import annotations

import pathlib
import sys

import numpy as np

from micrl_planner.evaluation.config import EXPERT, KINDS, label, published
from micrl_planner.evaluation.protocol import rates
from micrl_planner.evaluation.tasks import TestTask


def paired(a, b) -> tuple[float, float, float]:
    """Mean of a − b over paired layouts and its 95 % t-interval (lo, hi); "a beats b" means
    the whole interval lies above 0."""
    from scipy import stats

    d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    m = float(d.mean())
    if len(d) < 2 or d.std(ddof=1) == 0:
        return m, m, m
    h = float(stats.t.ppf(0.975, len(d) - 1) * d.std(ddof=1) / np.sqrt(len(d)))
    return m, m - h, m + h


def table_markdown(results: dict) -> str:
    """Table 1's drone row, ours beside the paper's."""
    names = list(results['methods'])
    head = '| metric | ' + ' | '.join(label(m) for m in names) + ' |'
    rule = '| --- |' + ' --- |' * len(names)

    def cell(m, key):
        r = results['methods'][m]
        if r[key + '_mean'] is None:            # no rollouts flown (--kinds)
            return '—'
        return f"{r[key + '_mean']:.2f} ± {r[key + '_std']:.2f}"

    pub = published()

    def paper(m, key):
        if m not in pub:
            return '—'
        mean, std = pub[m][key]
        return f'{mean:.2f} ± {std:.2f}'

    rows = [head, rule]
    for key in ('sr', 'cvr'):
        rows.append(f'| {key.upper()} (ours) | ' + ' | '.join(cell(m, key) for m in names) + ' |')
        rows.append(f'| {key.upper()} (paper) | ' + ' | '.join(paper(m, key) for m in names)
                    + ' |')
    def plain(key, fmt='{:.2f}'):
        return ' | '.join('—' if results['methods'][m].get(key) is None
                          else fmt.format(results['methods'][m][key]) for m in names)

    for key, title in (('spl_mean', 'SPL'), ('greedy_sr', 'greedy SR'),
                       ('greedy_cvr', 'greedy CVR'), ('greedy_spl', 'greedy SPL'),
                       ('closed_sr', 'closed-loop SR'), ('closed_cvr', 'closed-loop CVR'),
                       ('closed_spl', 'closed-loop SPL'),
                       ('clearance_min', 'least clearance (m)'),
                       ('constraint_auc', 'constraint AUC')):
        rows.append(f'| {title} | {plain(key)} |')
    rows.append('| solver calls | ' + ' | '.join(
        f"{results['methods'][m]['solver_calls']:.0f}" for m in names) + ' |')
    title = (f"protocol `{results['protocol']}`, mode `{results['mode']}`, gusts "
             f"{results['gust_prob']}, {results['tasks']} test layouts × "
             f"{results['rollouts']} rollouts, seed {results['seed']}"
             + (f", budget {results['budget']} solver calls" if results.get('budget') else '')
             + (', wind ({:g}, {:g}) m/s'.format(*results['wind']) if any(results.get('wind', ()))
                else ''))
    return title + '\n\n' + '\n'.join(rows)


def save_maps(models: dict, path: pathlib.Path) -> pathlib.Path | None:
    """The adapted maps of every (method, task) as one compressed NumPy archive (for
    ``replay --maps``): arrays ``TASK|METHOD|cost`` and ``TASK|METHOD|reward`` (ny, nx) float32,
    the mean over actions on the 0.1 m lattice (NaN where every move is blocked), and
    ``TASK|METHOD|extent`` [x0, x1, y0, y1] (m, cell edges). None when there are no models."""
    arrays = {}
    for (method, task_id), model in models.items():
        key = f'{task_id}|{method}'
        arrays[f'{key}|cost'] = np.asarray(model.cost_map('mean'), dtype=np.float32)
        arrays[f'{key}|reward'] = np.asarray(model.reward_map('mean'), dtype=np.float32)
        arrays[f'{key}|extent'] = np.asarray(model.map_extent(), dtype=np.float64)
    if not arrays:
        return None
    np.savez_compressed(path, **arrays)
    return path


def _drawn_rates(results: dict) -> tuple[str, dict]:
    """The kind of flight the chart draws (the first flown of ``KINDS``: the sampled rollouts,
    else greedy, else closed-loop) and {row: (SR, its std, CVR, its std) over layouts}. The
    expert's are its demonstrations from the same starts, its only flights."""
    kind = next((k for k in KINDS if k in results.get('kinds', KINDS)), KINDS[0])
    ids = sorted({e['task'] for e in results.get('episodes', ())})
    out = {}
    for m, r in results['methods'].items():
        if kind == KINDS[0] or m == EXPERT:
            out[m] = (r['sr_mean'], r['sr_std'], r['cvr_mean'], r['cvr_std'])
            continue
        sr, cvr = rates(results['episodes'], m, ids, kind)
        out[m] = tuple(float(f(v)) for v in (sr, cvr) for f in (np.nanmean, np.nanstd))
    return kind, out


def table_figure(results: dict):
    """Bar chart of the table (mean ± std over layouts) for the kind of flight
    ``_drawn_rates`` picks, a matplotlib figure. The paper's Table 1 figures were counted
    in its Gazebo simulator of the real drone from the demonstration start distribution, so
    they are drawn only beside the sampled rollouts of protocol ``paper`` in dynamic mode."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    kind, drawn = _drawn_rates(results)
    names = list(drawn)
    comparable = (results['protocol'], results['mode'], kind) == ('paper', 'dynamic', KINDS[0])
    paper = published() if comparable else {}
    fig, ax = plt.subplots(figsize=(8, 3.5))
    x = np.arange(len(names))
    for k, (key, off) in enumerate((('sr', -0.2), ('cvr', 0.2))):
        ours = [drawn[m][2 * k] for m in names]
        err = [drawn[m][2 * k + 1] for m in names]
        ax.bar(x + off, ours, 0.38, yerr=err, capsize=3, label=f'{key.upper()} (ours)',
               color=('tab:green', 'tab:red')[k])
        if paper:
            pub = [paper.get(m, {}).get(key, (np.nan, 0))[0] for m in names]
            ax.scatter(x + off, pub, marker='_', s=300, color='k',
                       label='paper (Table 1)' if k == 0 else None, zorder=3)
    ax.set_xticks(x, [label(m) for m in names])
    top = max(1.0, *(v[0] + v[1] for m in names for v in (drawn[m][:2], drawn[m][2:])))
    ax.set_ylim(0, top + 0.05)                     # error bars never clipped
    flights = 'rollouts' if kind == KINDS[0] else f'{kind} flights' + (
        ' (the expert: its own)' if EXPERT in drawn else '')
    ax.set_ylabel(f'rate over {flights}\n(mean ± std over layouts)', fontsize=8)
    ax.set_title(f"SR / CVR, protocol {results['protocol']}, mode {results['mode']}, "
                 f"{results['tasks']} layouts",
                 fontsize=10)
    ax.legend(fontsize=8, loc='upper left', bbox_to_anchor=(1.0, 1.0),
              title=None if paper else "paper's figures: protocol\npaper, dynamic only",
              title_fontsize=7)
    fig.tight_layout()
    return fig


def save_table(results: dict, path: pathlib.Path) -> None:
    """``table_figure`` saved as a PNG."""
    import matplotlib.pyplot as plt

    fig = table_figure(results)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def save_plots(results: dict, tasks: list[TestTask], models: dict, out_dir: pathlib.Path):
    """The table's bar chart (``save_table``), per layout the arena with demo, greedy paths,
    cost map, and every adapted map in ``maps.npz`` (``save_maps``)."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    from drone_sim.arena import ARENA, scene

    out_dir.mkdir(parents=True, exist_ok=True)
    save_maps(models, out_dir / 'maps.npz')
    save_table(results, out_dir / 'table.png')
    names = list(results['methods'])

    learned = [m for m in names if m != EXPERT]
    for task in tasks:
        panels = learned or [EXPERT]
        fig, axes = plt.subplots(1, len(panels), figsize=(2.9 * len(panels), 4.4),
                                 squeeze=False)
        # The mean over headings: a learned cost is often saturated (c ≈ C_c) for some
        # heading everywhere, so its max shows nothing. One colour scale for every cost panel
        # of the figure; Meta-IRL learns no cost: its reward, on a scale of its own.
        costs = [np.asarray(m.cost_map('mean')) for m in
                 (models.get((k, task.task_id)) for k in panels) if m is not None
                 and m.model.use_cost]
        scale = (dict(vmin=float(np.nanmin([np.nanmin(c) for c in costs])),
                      vmax=float(np.nanmax([np.nanmax(c) for c in costs]))) if costs else {})
        for ax, method in zip(axes[0], panels, strict=True):
            model = models.get((method, task.task_id))
            if model is not None:
                grid, what, lim = np.asarray(model.cost_map('mean')), 'mean_a c(s, a)', scale
                if not model.model.use_cost:
                    grid, what, lim = np.asarray(model.reward_map('mean')), 'mean_a r(s, a)', {}
                im = ax.imshow(grid, origin='lower', extent=model.map_extent(), cmap='magma',
                               **lim)
                bar = fig.colorbar(im, ax=ax, fraction=0.08, pad=0.02, format='%.3g')
                bar.ax.tick_params(labelsize=6)
                bar.set_label(what, fontsize=7)
            for box in scene(task.layout)[4:]:                  # goal pad, obstacle
                x0, x1, y0, y1 = box.footprint()
                ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, lw=2,
                                       ec='lime' if box.name == 'goal' else 'cyan'))
            ax.plot(task.demo.states[:, 0], task.demo.states[:, 1], '--', color='deepskyblue',
                    lw=2, label='demonstration')
            seen = set()              # one legend entry per outcome, not per flight
            for e in results['episodes']:
                if e['task'] == task.task_id and e['kind'] == 'greedy' and e['method'] == method:
                    p = np.asarray(e['path'])
                    good = e['event'] == 'goal'
                    ax.plot(p[:, 0], p[:, 1], lw=1.2, alpha=0.9,
                            color=('w' if model is not None else 'k') if good else 'red',
                            label=None if e['event'] in seen else f"greedy: {e['event']}")
                    seen.add(e['event'])
            ax.set_xlim(0, ARENA.x_max)
            ax.set_ylim(0, ARENA.y_max)
            ax.set_aspect('equal')
            ax.set_xlabel('x (m)', fontsize=7)
            ax.set_ylabel('y (m)', fontsize=7)
            ax.set_title(label(method), fontsize=9)
            ax.legend(fontsize=6, loc='upper left')
        flights = (', greedy flights from the rollout starts'
                   if 'greedy' in results.get('kinds', ()) else '')
        fig.suptitle(f'{task.task_id}: demonstration{flights}, learned cost map', fontsize=9)
        fig.tight_layout()
        fig.savefig(out_dir / f'{task.task_id}.png', dpi=100)
        plt.close(fig)


def check(results: dict) -> int:
    """The CI gate: M-ICRL no worse than ICRL on SR and CVR."""
    m, i = results['methods'].get('micrl'), results['methods'].get('icrl')
    if m is None or i is None:
        print('evaluate --check needs both micrl and icrl', file=sys.stderr)
        return 2
    ok = m['sr_mean'] >= i['sr_mean'] and m['cvr_mean'] <= i['cvr_mean']
    verdict = 'PASS' if ok else 'FAIL'
    lm, li = label('micrl'), label('icrl')
    print(f"check {verdict}: {lm} SR {m['sr_mean']:.2f} vs {li} {i['sr_mean']:.2f}, "
          f"CVR {m['cvr_mean']:.2f} vs {li} {i['cvr_mean']:.2f}")
    return 0 if ok else 1

