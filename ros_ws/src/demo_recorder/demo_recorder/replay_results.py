"""The results view of `replay`: an ``evaluate`` results.json (+ maps.npz) → one top-down view
per test layout.

Split from replay.py (the CLI, bags and sinks) because this part is as long again: reading and
checking the maps, one shared colour scale, the palette and the legend, flights on the time
axis and the blueprint of the layout views.

Entities (static unless said; ``<m>`` a method, ``<task>`` a test layout)::

    results/<task>                      Transform3D y → −y: 2D views draw +y down, this
                                        puts +y up (the arena as seen from above)
    results/<task>/arena/{walls,goal,obstacle}   Boxes2D footprints (drone_sim.arena.scene)
    results/<task>/maps/<m>/{cost,reward}        Image; pixel (row i, column j) is map cell
                                        [i, j] (row 0 = lowest y), placed on its extent
    results/<task>/demo                 the demonstration, when maps.npz holds TASK|demo
    results/<task>/<m>/<kind>_<i>       one flight: its path (LineStrips2D in the colour of <m>)
    results/<task>/<m>/contacts         Points2D at the last pose of 'obstacle'/'wall' flights
    results/<task>/<m>/drones           Boxes2D: the hull of each flight of <m> over the
                                        ``sim_time`` timeline (step k at k · 0.1 s, as bags)
    results/<task>/legend               the method names in their colours, beside the arena
    results/legend                      TextDocument: colours, SR / CVR, the colour scale

maps.npz (``evaluate --plots DIR`` writes DIR/maps.npz, micrl_planner.evaluation.report
.save_maps): ``TASK|METHOD|cost`` and ``TASK|METHOD|reward`` (ny, nx), row 0 = lowest y, NaN
where blocked (drawn transparent), ``TASK|METHOD|extent`` = [x0, x1, y0, y1] (cell edges, m);
optionally ``TASK|demo`` (T, 3), the demonstration's states (results.json holds none). All
cost maps share one colour scale (``MAP_SCALES``: log10 by default, as costs of different
methods differ by orders of magnitude; linear on request), all reward maps another (linear).
In the blueprint the cost map of the first learned method is shown, every other map is hidden:
toggle them per method in the blueprint panel (results/<task>/maps/<m>).
"""

from __future__ import annotations

import itertools
import json
import pathlib

import numpy as np

from demo_recorder.bag import STEP_PERIOD_NS
from demo_recorder.loader import BagError
from drone_sim import style
from drone_sim.arena import ARENA, Layout, scene
from drone_sim.files import read_regular

#: method → RGB, FALLBACK, colour names, contacts: drone_sim.style (one palette for every figure
#: and view). Labels come from the results file ("labels", written by `evaluate` from its
#: method registry; a file written before evaluate wrote them shows the methods' names).
COLOURS = style.METHOD_RGB
CONTACT_RGB = style.CONTACT_RGB
MAP_SCALES = ('log', 'linear')
#: the colour maps of drone_sim.style, sampled at 0, 1/8, …, 1 (low → dark, high → bright):
#: magma for cost, viridis for reward.
_CMAPS = {
    'cost': np.array([(0, 0, 4), (28, 16, 68), (79, 18, 123), (129, 37, 129), (181, 54, 122),
                      (229, 80, 100), (251, 135, 97), (254, 194, 135), (252, 253, 191)], float),
    'reward': np.array([(68, 1, 84), (71, 45, 123), (59, 82, 139), (44, 114, 142),
                        (33, 145, 140), (40, 174, 128), (94, 201, 98), (173, 220, 48),
                        (253, 231, 37)], float)}
_LEGEND_X = ARENA.x_max + 0.8           # the in-view legend's column, right of the arena (m)


#: The largest results.json read (bytes).
MAX_RESULTS_BYTES = 256 * 2**20


def read_results(path) -> dict:
    """An `evaluate` results.json (micrl_planner.cli.evaluate's format): needs episodes[] with
    path and layout."""
    path = pathlib.Path(path)
    try:
        if not path.exists():
            raise FileNotFoundError(path)
        data = json.loads(read_regular(path, MAX_RESULTS_BYTES))
        episodes = data['episodes']
        for e in episodes:
            Layout(goal=tuple(e['layout']['goal']), obstacle=tuple(e['layout']['obstacle']))
            p = np.asarray(e['path'], dtype=float)
            if p.ndim != 2 or p.shape[1] != 3 or len(p) == 0:
                raise ValueError(f'episode path of shape {p.shape}, expected (T, 3)')
    except FileNotFoundError:
        raise BagError(path, 'no such file') from None
    except (OSError, ValueError, KeyError, TypeError, RecursionError) as err:
        raise BagError(path, f'not a usable results file ({type(err).__name__}: {err})') \
            from None
    return data


def default_maps(results) -> pathlib.Path | None:
    """maps.npz beside results.json as `evaluate` leaves it (``--plots plots``, the default:
    <dir>/plots/maps.npz), else <dir>/maps.npz; None when neither exists."""
    here = pathlib.Path(results).parent
    return next((p for p in (here / 'plots' / 'maps.npz', here / 'maps.npz') if p.is_file()),
                None)


def read_maps(path) -> tuple[dict, dict]:
    """maps.npz → ({(task, method): {'cost', 'reward': (ny, nx), 'extent': (4,)}},
    {task: demonstration states (T, 3)}). Raises BagError (one line) on a bad file."""
    path = pathlib.Path(path)
    maps: dict = {}
    demos = {}
    try:
        with np.load(path, allow_pickle=False) as z:
            for key in z.files:
                parts = key.split('|')
                a = np.asarray(z[key], dtype=float)
                if len(parts) == 2 and parts[1] == 'demo':
                    if a.ndim != 2 or a.shape[1] != 3:
                        raise ValueError(f'{key} has shape {a.shape}, expected (T, 3)')
                    demos[parts[0]] = a
                elif len(parts) == 3 and parts[2] in ('cost', 'reward', 'extent'):
                    maps.setdefault((parts[0], parts[1]), {})[parts[2]] = a
        for (task, method), m in maps.items():
            if 'extent' not in m or m['extent'].shape != (4,) \
                    or not np.isfinite(m['extent']).all() \
                    or not (m['extent'][0] < m['extent'][1] and m['extent'][2] < m['extent'][3]):
                raise ValueError(f'{task}|{method}|extent missing or not [x0 < x1, y0 < y1]')
            for kind in ('cost', 'reward'):
                if kind in m and m[kind].ndim != 2:
                    raise ValueError(f'{task}|{method}|{kind} has shape {m[kind].shape}')
    except FileNotFoundError:
        raise BagError(path, 'no such file') from None
    except (OSError, ValueError, EOFError) as err:
        raise BagError(path, f'not a usable maps file ({type(err).__name__}: {err})') from None
    return maps, demos


def method_styles(names, labels=None) -> dict[str, tuple[str, tuple, int]]:
    """method → (label, RGB, class id ≥ 1), in the order given; one colour per method; the
    label is ``labels[method]``, else the method's name."""
    out = {}
    labels = labels or {}
    spare = itertools.cycle(style.FALLBACK)
    for k, name in enumerate(dict.fromkeys(names)):
        out[name] = (str(labels.get(name, name)), COLOURS.get(name) or next(spare), k + 1)
    return out


def map_range(grids, scale: str = 'linear') -> tuple[float, float]:
    """(lo, hi) of the finite values of every grid after ``scale``; one range for all."""
    vals = [g[np.isfinite(g)] for g in (_scaled(g, scale) for g in grids)]
    vals = np.concatenate(vals) if vals else np.zeros(0)
    if vals.size == 0:
        return 0.0, 1.0
    lo, hi = float(vals.min()), float(vals.max())
    return (lo, hi) if hi > lo else (lo, lo + 1.0)


def _scaled(grid: np.ndarray, scale: str) -> np.ndarray:
    if scale == 'linear':
        return np.asarray(grid, dtype=float)
    with np.errstate(divide='ignore', invalid='ignore'):
        return np.log10(np.where(grid > 0, grid, np.nan))      # ≤ 0: no log, transparent


def colorize(grid: np.ndarray, lo: float, hi: float, scale: str = 'linear',
             kind: str = 'cost') -> np.ndarray:
    """(ny, nx) → RGBA uint8 (ny, nx, 4) in the colour map of ``kind`` ('cost': magma,
    'reward': viridis) over [lo, hi] (after ``scale``); NaN (blocked, or ≤ 0 on a log scale)
    → transparent."""
    g = _scaled(grid, scale)
    u = np.clip((g - lo) / (hi - lo), 0.0, 1.0)
    ok = np.isfinite(u)
    u = np.where(ok, u, 0.0)
    cmap = _CMAPS[kind]
    knots = np.linspace(0.0, 1.0, len(cmap))
    rgb = np.stack([np.interp(u, knots, cmap[:, c]) for c in range(3)], axis=-1)
    return np.concatenate([rgb, np.where(ok, 255, 0)[..., None]], axis=-1).astype(np.uint8)


def _log_layout(rec, base: str, layout: Layout) -> None:
    import rerun as rr

    rec.log(base, rr.Transform3D(scale=[1.0, -1.0, 1.0]), static=True)
    colours = style.SCENE_RGB
    boxes: dict[str, list] = {}
    for box in scene(layout):
        boxes.setdefault(box.name, []).append(box.footprint())
    for name, fp in boxes.items():
        fp = np.array(fp)
        rec.log(f'{base}/arena/{name}',
                rr.Boxes2D(mins=fp[:, [0, 2]], sizes=fp[:, [1, 3]] - fp[:, [0, 2]],
                           colors=[colours[name]], radii=[0.06 if name != 'walls' else 0.03],
                           draw_order=20.0),
                static=True)


def _log_scale(rec, base: str) -> None:
    """A tick every metre along the arena's lower and left edges, labelled every 1 m (x) and
    2 m (y): the view's metre scale."""
    import rerun as rr

    xs = np.arange(0, int(ARENA.x_max) + 1)
    ys = np.arange(0, int(ARENA.y_max) + 1)
    ticks = [[(x, -0.05), (x, -0.25)] for x in xs] + [[(-0.05, y), (-0.25, y)] for y in ys]
    rec.log(f'{base}/scale/ticks', rr.LineStrips2D(ticks, colors=[(200, 200, 200)],
                                                   radii=[0.02], draw_order=21.0), static=True)
    labels = [(f'{x} m', (x, -0.45)) for x in xs] + \
        [(f'{y} m', (-0.55, y)) for y in ys if y % 2 == 0 and y > 0]
    rec.log(f'{base}/scale/labels',
            rr.Points2D([p for _, p in labels], radii=[0.0], labels=[s for s, _ in labels],
                        show_labels=True, colors=[(200, 200, 200)], draw_order=21.0),
            static=True)


def _log_colorbar(rec, base: str, lo: float, hi: float, scale: str) -> None:
    """The cost map's colour bar right of the arena (an image, dark = low, bright = high),
    labelled with the cost per step at both ends and the middle."""
    import rerun as rr

    n, x0, y0, w, h = 64, ARENA.x_max + 0.5, 0.5, 0.35, 5.0
    column = colorize(np.linspace(lo, hi, n)[:, None], lo, hi, 'linear', 'cost')
    rec.log(f'{base}/colorbar/image', rr.Image(column, draw_order=45.0,
                                               magnification_filter='Linear'), static=True)
    rec.log(f'{base}/colorbar/image', rr.Transform3D(translation=[x0, y0, 0.0],
                                                     scale=[w, h / n, 1.0]), static=True)

    def shown(v):
        return f'{10 ** v:.3g}' if scale == 'log' else f'{v:.3g}'
    ends = [(y0, lo), (y0 + h / 2, (lo + hi) / 2), (y0 + h, hi)]
    rec.log(f'{base}/colorbar/labels',
            rr.Points2D([(x0 + w + 0.1, y) for y, _ in ends], radii=[0.0],
                        labels=[shown(v) for _, v in ends[:-1]] + [f'{shown(hi)} cost/step'],
                        show_labels=True, colors=[(220, 220, 220)], draw_order=45.0),
            static=True)


def _log_maps(rec, base: str, task: str, maps: dict, ranges: dict, scale: str) -> list[str]:
    """Log the cost and reward maps of ``task``; returns their entity paths."""
    import rerun as rr

    out = []
    for (t, method), m in maps.items():
        if t != task:
            continue
        x0, x1, y0, y1 = m['extent']
        for kind in ('cost', 'reward'):
            if kind not in m:
                continue
            ny, nx = m[kind].shape
            lo, hi = ranges[kind]
            path = f'{base}/maps/{method}/{kind}'
            rgba = colorize(m[kind], lo, hi, scale if kind == 'cost' else 'linear', kind)
            rec.log(path, rr.Image(rgba, draw_order=-10.0, magnification_filter='Linear'),
                    static=True)
            rec.log(path, rr.Transform3D(translation=[x0, y0, 0.0],
                                         scale=[(x1 - x0) / nx, (y1 - y0) / ny, 1.0]),
                    static=True)
            out.append(path)
    return out


def _log_flights(rec, base: str, method: str, style, episodes: list[dict]) -> None:
    """One method's flights in one layout: paths, contacts, and the hulls over time."""
    import rerun as rr

    label, rgb, cid = style
    counters: dict[str, int] = {}
    contacts = []
    paths = []
    for e in episodes:
        kind = str(e.get('kind', 'rollout'))
        i = counters.get(kind, 0)
        counters[kind] = i + 1
        xy = np.asarray(e['path'], dtype=float)[:, :2]
        greedy = kind == 'greedy'
        event = str(e.get('event', ''))
        rec.log(f'{base}/{method}/{kind}_{i:03d}',
                rr.LineStrips2D([xy], colors=[(*rgb, 255 if greedy else 150)],
                                radii=[0.05 if greedy else 0.025], class_ids=[cid],
                                labels=[f'{label} {kind} {i}: {event}'], show_labels=False,
                                draw_order=30.0 if greedy else 25.0),
                static=True)
        if event in CONTACT_RGB:
            contacts.append((xy[-1], CONTACT_RGB[event]))
        paths.append(xy)
    if contacts:
        rec.log(f'{base}/{method}/contacts',
                rr.Points2D([p for p, _ in contacts], colors=[c for _, c in contacts],
                            radii=[0.14], class_ids=[cid], draw_order=40.0), static=True)
    # Every flight's hull over sim_time; a finished flight rests at its last pose.
    steps = max(len(p) for p in paths)
    centres = np.stack([np.concatenate([p, np.repeat(p[-1:], steps - len(p), axis=0)])
                        for p in paths], axis=1)                      # (steps, flights, 2)
    drones = f'{base}/{method}/drones'
    half = ARENA.drone_size[0] / 2
    rec.log(drones, rr.Boxes2D.from_fields(half_sizes=[(half, half)], colors=[rgb],
                                           radii=[0.03], class_ids=[cid], draw_order=35.0),
            static=True)
    rec.send_columns(drones,
                     indexes=[rr.TimeColumn('sim_time',
                                            duration=np.arange(steps) * STEP_PERIOD_NS * 1e-9)],
                     columns=rr.Boxes2D.columns(
                         centers=centres.reshape(-1, 2)).partition([len(paths)] * steps))


def _legend_text(data: dict, styles: dict, ranges: dict, scale: str, first) -> str:
    """The text legend (markdown): colours, SR / CVR per method, what the floor shows."""
    rows = ['| method | colour | SR | CVR |', '| --- | --- | --- | --- |']
    for name, (label, rgb, _) in styles.items():
        m = data.get('methods', {}).get(name, {})
        sr, cvr = (f"{m[k + '_mean']:.2f}±{m[k + '_std']:.2f}" if k + '_mean' in m else '—'
                   for k in ('sr', 'cvr'))
        rows.append(f'| {label} | {style.COLOR_NAMES.get(tuple(rgb), str(rgb))} | {sr} | '
                    f'{cvr} |')
    text = [f"### {data.get('protocol', '?')} / {data.get('mode', '?')}", '', *rows, '',
            'Green square: the goal; red box: the obstacle; ticks every metre along the walls. '
            'Thick lines: greedy flights; thin: stochastic rollouts; red dots: obstacle '
            'contacts, grey: wall contacts. Small squares: each hull at the time cursor '
            '(`sim_time`, step k at k · 0.1 s): drag the time bar to replay the flights.']
    if first is not None:
        lo, hi = ranges['cost']
        lo, hi = (10 ** lo, 10 ** hi) if scale == 'log' else (lo, hi)
        text += ['', f'Floor: the cost map {styles[first][0]} learned (mean over headings); '
                 f'magma on one {scale} scale for all methods and layouts, dark {lo:.3g} … '
                 f'bright {hi:.3g} per step (the colour bar right of the arena). The other cost '
                 f'maps and the reward maps (viridis, linear, {ranges["reward"][0]:.3g} … '
                 f'{ranges["reward"][1]:.3g}; bright = high reward): toggle them in the '
                 'blueprint panel, results/<task>/maps/<method>.']
    return '\n'.join(text)


def log_results(rec, data: dict, maps: dict | None = None, demos: dict | None = None,
                scale: str = 'log') -> tuple[int, list[str], dict]:
    """Log every episode of a results dict (and the maps); returns (episodes logged, the task
    ids in order, {'styles', 'maps': [entity paths], 'first': learned method shown})."""
    import rerun as rr

    maps, demos = maps or {}, demos or {}
    by_task: dict[str, dict[str, list]] = {}
    layouts = {}
    for e in data['episodes']:
        task = str(e.get('task', 'task'))
        layouts.setdefault(task, Layout(goal=tuple(e['layout']['goal']),
                                        obstacle=tuple(e['layout']['obstacle'])))
        by_task.setdefault(task, {}).setdefault(str(e.get('method', 'method')), []).append(e)
    names = [m for t in by_task.values() for m in t] + [m for _, m in maps]
    labels = data.get('labels')
    styles = method_styles(names, labels if isinstance(labels, dict) else None)
    rec.log('results', rr.AnnotationContext([rr.ClassDescription(info=rr.AnnotationInfo(
        id=cid, label=label, color=rgb)) for label, rgb, cid in styles.values()]), static=True)
    ranges = {kind: map_range([m[kind] for m in maps.values() if kind in m],
                              scale if kind == 'cost' else 'linear')
              for kind in ('cost', 'reward')}
    map_paths = []
    for task, methods in by_task.items():
        base = f'results/{task}'
        _log_layout(rec, base, layouts[task])
        _log_scale(rec, base)
        map_paths += _log_maps(rec, base, task, maps, ranges, scale)
        if any(t == task for t, _ in maps):
            _log_colorbar(rec, base, *ranges['cost'], scale)
        if task in demos:
            rec.log(f'{base}/demo', rr.LineStrips2D([demos[task][:, :2]], colors=[(255, 255, 255)],
                                                    radii=[0.04], labels=['demonstration'],
                                                    draw_order=28.0), static=True)
        shown = [m for m in styles if m in methods]
        rec.log(f'{base}/legend',
                rr.Points2D([(_LEGEND_X, ARENA.y_max - 0.3 - 0.8 * k) for k in range(len(shown))],
                            radii=[0.18], class_ids=[styles[m][2] for m in shown],
                            labels=[styles[m][0] for m in shown], show_labels=True,
                            draw_order=50.0), static=True)
        for method, eps in methods.items():
            _log_flights(rec, base, method, styles[method], eps)
    learned = [m for m in styles if m != 'expert' and any((t, m) in maps for t in by_task)]
    first = learned[0] if learned else None
    rec.log('results/legend', rr.TextDocument(_legend_text(data, styles, ranges, scale, first),
                                              media_type=rr.MediaType.MARKDOWN), static=True)
    return (sum(len(v) for t in by_task.values() for v in t.values()), list(by_task),
            {'styles': styles, 'maps': map_paths, 'first': first})


def results_view(tasks: list[str], info: dict):
    """The blueprint part: a grid of top-down 2D views (one per layout) and the text legend.
    Shows the cost map of ``info['first']``; hides the other maps (toggle in the panel)."""
    import rerun.blueprint as rrb

    views = []
    for task in tasks:
        base = f'results/{task}'
        shown = f'{base}/maps/{info["first"]}/cost'
        hidden = {p: rrb.EntityBehavior(visible=False) for p in info['maps']
                  if p.startswith(base + '/') and p != shown}
        views.append(rrb.Spatial2DView(
            origin='results', contents=f'+ {base}/**', name=task, overrides=hidden,
            visual_bounds=rrb.VisualBounds2D(x_range=[-1.0, _LEGEND_X + 1.6],
                                             y_range=[-ARENA.y_max - 0.3, 0.8])))
    grid = rrb.Grid(*views, grid_columns=min(len(views), 5))
    legend = rrb.TextDocumentView(origin='results/legend', name='legend')
    return rrb.Horizontal(grid, legend, column_shares=[3, 1], name='results')
