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
    from scipy.special import stdtrit  # the t quantile (scipy.stats.t.ppf's own)

    d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    m = float(d.mean())
    if len(d) < 2 or d.std(ddof=1) == 0:
        return m, m, m
    h = float(stdtrit(len(d) - 1, 0.975) * d.std(ddof=1) / np.sqrt(len(d)))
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


def save_maps(models: dict, path: pathlib.Path, demos: dict | None = None) -> pathlib.Path | None:
    """The adapted maps of every (method, task) as one compressed NumPy archive (for
    ``replay --maps``): arrays ``TASK|METHOD|cost`` and ``TASK|METHOD|reward`` (ny, nx) float32,
    the mean over actions on the 0.1 m lattice (NaN where every move is blocked), and
    ``TASK|METHOD|extent`` [x0, x1, y0, y1] (m, cell edges); ``demos`` ({task: states (T, 3)})
    as ``TASK|demo``. None when there are no models."""
    arrays = {f'{task}|demo': np.asarray(states, dtype=float)
              for task, states in (demos or {}).items()}
    for (method, task_id), model in models.items():
        key = f'{task_id}|{method}'
        arrays[f'{key}|cost'] = np.asarray(model.cost_map('mean'), dtype=np.float32)
        arrays[f'{key}|reward'] = np.asarray(model.reward_map('mean'), dtype=np.float32)
        arrays[f'{key}|extent'] = np.asarray(model.map_extent(), dtype=np.float64)
    if len(arrays) == len(demos or {}):
        return None
    np.savez_compressed(path, **arrays)
    return path


def interval_of_mean(values, seed: int = 0, n_boot: int = 2000) -> tuple[float, float, float]:
    """(mean, lo, hi): the mean of per-layout rates and its 95 % bootstrap percentile interval
    (resampling layouts, ``seeds.bootstrap_rng``), which stays inside [0, 1] as a rate does;
    NaNs dropped."""
    from drone_sim.seeds import bootstrap_rng

    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return (np.nan, np.nan, np.nan)
    rng = bootstrap_rng(seed)
    means = rng.choice(v, size=(n_boot, v.size), replace=True).mean(axis=1)
    return float(v.mean()), float(np.quantile(means, 0.025)), float(np.quantile(means, 0.975))


def _clipped(mean: float, std: float, n: int) -> tuple[float, float, float]:
    h = 1.96 * std / np.sqrt(n)
    return (mean, max(0.0, mean - h), min(1.0, mean + h))


def rate_intervals(results: dict) -> tuple[str, dict]:
    """The kind of flight the chart draws (the first flown of ``KINDS``: the sampled rollouts,
    else greedy, else closed-loop) and {row: (SR, CVR), each ``interval_of_mean`` over the
    layouts}. The expert's are its demonstrations from the same starts, its only flights.
    ``results``: a results.json, or a summary of one with per-layout rates ('per_layout':
    {row: {kind: {'sr': [...], 'cvr': [...]}}}, as docs/results/*.json keep them)."""
    kind = next((k for k in KINDS if k in results.get('kinds', KINDS)), KINDS[0])
    out = {}
    ids = sorted({e['task'] for e in results.get('episodes', ())})
    for m in results['methods']:
        if 'episodes' in results:
            own = kind if m != EXPERT else next(
                (e['kind'] for e in results['episodes'] if e['method'] == m), kind)
            sr, cvr = rates(results['episodes'], m, ids, own)
        elif 'per_layout' in results:
            flown = results['per_layout'][m]
            rows = flown.get(kind) or next(iter(flown.values()))
            sr, cvr = rows['sr'], rows['cvr']
        else:                    # a summary alone: its t-interval, clipped to [0, 1]
            r, n = results['methods'][m], max(2, int(results.get('tasks', 2)))
            out[m] = tuple(_clipped(r[f'{k}_mean'], r[f'{k}_std'], n) for k in ('sr', 'cvr'))
            continue
        out[m] = (interval_of_mean(sr), interval_of_mean(cvr))
    return kind, out


def table_figure(results: dict):
    """Bar chart of the table for the kind of flight ``rate_intervals`` picks, a matplotlib
    figure: per method (its colour, drone_sim.style) SR and CVR, the mean over layouts with its
    95 % bootstrap interval. The paper's Table 1 figures were counted in its Gazebo simulator
    of the real drone from the demonstration start distribution, so they are drawn only beside
    the sampled rollouts of protocol ``paper`` in dynamic mode."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    from drone_sim import style

    kind, drawn = rate_intervals(results)
    names = list(drawn)
    comparable = (results['protocol'], results['mode'], kind) == ('paper', 'dynamic', KINDS[0])
    paper = published() if comparable else {}
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), sharey=True)
    x = np.arange(len(names))
    for k, (ax, key, title) in enumerate(zip(axes, ('sr', 'cvr'), (
            'success rate (SR): reached the goal, no contact before',
            'constraint violation rate (CVR): touched the obstacle'), strict=True)):
        mean = np.array([drawn[m][k][0] for m in names])
        err = np.array([[drawn[m][k][0] - drawn[m][k][1], drawn[m][k][2] - drawn[m][k][0]]
                        for m in names]).T
        ax.bar(x, mean, 0.7, yerr=err, capsize=3, color=[style.mpl(m) for m in names],
               edgecolor='k', linewidth=0.5)
        for xi, m in zip(x, names, strict=True):
            ax.text(xi, drawn[m][k][2] + 0.015, f'{drawn[m][k][0]:.2f}', ha='center',
                    fontsize=7)
        if paper:
            pub = [paper.get(m, {}).get(key, (np.nan, 0))[0] for m in names]
            ax.scatter(x, pub, marker='_', s=400, color='k', zorder=3,
                       label="the paper's Table 1")
            ax.legend(fontsize=7, loc='upper right')
        ax.set_xticks(x, [label(m) for m in names], fontsize=8)
        ax.set_ylim(0, 1.1)
        ax.set_title(title, fontsize=9)
        ax.grid(axis='y', alpha=0.3)
    flights = 'sampled rollouts' if kind == KINDS[0] else f'{kind} flights'
    axes[0].set_ylabel(f'share of {flights} per layout\n(mean, bars: 95 % interval)',
                       fontsize=8)
    fig.suptitle(f"protocol {results['protocol']}, mode {results['mode']}, {results['tasks']} "
                 f"layouts (seed {results.get('seed', '?')}), {flights}"
                 + ('' if paper else " (the paper's Table 1: drawn beside protocol paper, "
                    'dynamic only)'), fontsize=9)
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
    from matplotlib import patheffects
    from matplotlib.colors import LogNorm
    from matplotlib.patches import Rectangle

    from drone_sim import style
    from drone_sim.arena import ARENA, scene

    out_dir.mkdir(parents=True, exist_ok=True)
    save_maps(models, out_dir / 'maps.npz')
    save_table(results, out_dir / 'table.png')
    names = list(results['methods'])

    learned = [m for m in names if m != EXPERT]
    # a dark edge, so lines read on the bright and the dark ends of a map alike
    outline = [patheffects.Stroke(linewidth=2.6, foreground='k'), patheffects.Normal()]
    for task in tasks:
        panels = learned or [EXPERT]
        fig, axes = plt.subplots(1, len(panels), figsize=(2.9 * len(panels), 5.0),
                                 squeeze=False)
        # The mean over headings: a learned cost is often saturated (c ≈ C_c) for some
        # heading everywhere, so its max shows nothing. One log colour scale for every cost
        # panel of the figure (costs of different methods differ by orders of magnitude);
        # Meta-IRL learns no cost: its reward, in the reward colour map, on a scale of its own.
        costs = [np.asarray(m.cost_map('mean')) for m in
                 (models.get((k, task.task_id)) for k in panels) if m is not None
                 and m.model.use_cost]
        positive = [c[np.isfinite(c) & (c > 0)] for c in costs]
        positive = np.concatenate(positive) if positive else np.zeros(0)
        norm = LogNorm(vmin=float(positive.min()), vmax=float(positive.max())) \
            if positive.size and positive.max() > positive.min() else None
        for ax, method in zip(axes[0], panels, strict=True):
            model = models.get((method, task.task_id))
            if model is not None:
                if model.model.use_cost:
                    grid = np.asarray(model.cost_map('mean'))
                    im = ax.imshow(np.where(grid > 0, grid, np.nan), origin='lower',
                                   extent=model.map_extent(), cmap=style.COST_CMAP, norm=norm)
                    what = 'learned cost c (mean over headings),\nlog scale: bright = avoid'
                else:
                    grid = np.asarray(model.reward_map('mean'))
                    im = ax.imshow(grid, origin='lower', extent=model.map_extent(),
                                   cmap=style.REWARD_CMAP)
                    what = 'learned reward r (mean over headings):\nbright = seek (no cost)'
                bar = fig.colorbar(im, ax=ax, fraction=0.08, pad=0.02)
                bar.ax.tick_params(labelsize=6)
                bar.set_label(what, fontsize=6)
            for box in scene(task.layout)[4:]:                  # goal pad, obstacle
                x0, x1, y0, y1 = box.footprint()
                ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, lw=2,
                                       ec=tuple(v / 255 for v in style.rgb(box.name))))
            ax.plot(task.demo.states[:, 0], task.demo.states[:, 1], '--', color='w', lw=1.5,
                    label='demonstration', path_effects=outline)
            seen = set()              # one legend entry per outcome, not per flight
            for e in results['episodes']:
                if e['task'] == task.task_id and e['kind'] == 'greedy' and e['method'] == method:
                    p = np.asarray(e['path'])
                    ax.plot(p[:, 0], p[:, 1], lw=1.2, alpha=0.9, path_effects=outline,
                            color=style.mpl(method) if method != EXPERT else 'w')
                    end = _END_MARKERS[e['event']] if e['event'] in _END_MARKERS else None
                    if end is not None:
                        marker, colour, text = end
                        ax.plot(*p[-1, :2], marker=marker, ms=6, mfc='none', mew=1.5,
                                color=colour, ls='none', path_effects=outline,
                                label=None if e['event'] in seen else text)
                        seen.add(e['event'])
            ax.plot([], [], color=style.mpl(method) if method != EXPERT else 'w', lw=1.2,
                    label=f'{label(method)}: greedy flights', path_effects=outline)
            ax.set_xlim(0, ARENA.x_max)
            ax.set_ylim(0, ARENA.y_max)
            ax.set_aspect('equal')
            ax.set_facecolor('0.25')
            ax.set_xlabel('x (m)', fontsize=7)
            ax.set_ylabel('y (m)', fontsize=7)
            ax.set_title(label(method), fontsize=9, color=style.mpl(method))
            ax.legend(fontsize=6, loc='upper center', bbox_to_anchor=(0.5, -0.13), frameon=False)
        flights = (', greedy flights from the rollout starts'
                   if 'greedy' in results.get('kinds', ()) else '')
        fig.suptitle(f"{task.task_id}: demonstration{flights}, each method's learned map "
                     '(green: goal, red: obstacle)', fontsize=9)
        fig.tight_layout()
        fig.savefig(out_dir / f'{task.task_id}.png', dpi=100)
        plt.close(fig)


#: how a greedy flight that did not reach the goal ends in the per-layout figures.
_END_MARKERS = {'obstacle': ('x', (0.9, 0.2, 0.15), 'touched the obstacle'),
                'wall': ('x', (0.6, 0.6, 0.6), 'touched a wall'),
                'timeout': ('o', (1.0, 1.0, 1.0), 'timed out')}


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

