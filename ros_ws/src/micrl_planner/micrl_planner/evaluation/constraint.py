"""Is the learned cost the constraint? How an adapted cost map separates obstacle from free.

    scores = constraint_scores(model, layout)   # {'auc': float, 'free_forbidden': float}

On the adapted model's 0.1 m lattice, a cell is *constrained* when the hull centred there
touches the layout's obstacle (``drone_sim.arena.obstacle_clearance`` ≤ 0: the obstacle grown
by the hull) and *free* otherwise. The score of a cell is its cost c(s, ·) averaged over the
actions (``AdaptedModel.cost_map('mean')``).

- ``auc``: ROC AUC of that score for constrained against free cells (Mann–Whitney, ties
  counted one half): 1 when every obstacle cell costs more than every free cell, 0.5 for a
  cost that does not know where the obstacle is (a learner that learns no cost scores 0.5).
- ``free_forbidden``: the share of free cells whose cost is at least half the cost network's
  bound C_c (25 of 50): the free arena the learned constraint forbids.
- ``obstacle_median``, ``free_median``: the cost's level, its median over the constrained and
  over the free cells of the max over actions (``cost_maps()['max']``, what a plan through the
  cell may pay at most).

One demonstration shows where the pilot flew, not where the obstacle is; a cost that is
"everything but the corridor" forbids much free space and ranks the obstacle no higher than
the rest of it.
"""

from __future__ import annotations

import numpy as np

from drone_sim.arena import Layout, obstacle_clearance

#: a free cell is forbidden when its cost is at least this share of the bound C_c
FORBID_SHARE = 0.5


def roc_auc(pos: np.ndarray, neg: np.ndarray) -> float:
    """P(score of a positive > score of a negative) + ½ P(tie), exactly (the Mann–Whitney
    U statistic over n_pos · n_neg, counted by binary search in the sorted negatives)."""
    pos, neg = np.asarray(pos, dtype=float).ravel(), np.asarray(neg, dtype=float).ravel()
    if pos.size == 0 or neg.size == 0:
        return float('nan')
    neg = np.sort(neg)
    below = np.searchsorted(neg, pos, side='left')          # negatives strictly below
    tied = np.searchsorted(neg, pos, side='right') - below  # negatives equal
    return float((below + 0.5 * tied).sum() / (pos.size * neg.size))


def constrained_cells(xs: np.ndarray, ys: np.ndarray, layout: Layout) -> np.ndarray:
    """(ny, nx) bool: the hull centred at the cell touches the obstacle."""
    return np.array([[obstacle_clearance(layout, x, y) <= 0.0 for x in xs] for y in ys])


def constraint_scores(model, layout: Layout) -> dict:
    """{'auc', 'free_forbidden', 'obstacle_median', 'free_median'} of an adapted model's
    cost map (module docstring)."""
    lat = model.model.lattice
    inside = constrained_cells(lat.xs, lat.ys, layout)
    maps = model.cost_maps()               # one evaluation of the cost network for both
    cost, peak = maps['mean'], maps['max']
    ok = np.isfinite(cost) & np.isfinite(peak)
    bound = float(model.model.cost_net.cfg.bound)
    free = cost[ok & ~inside]
    return {'auc': roc_auc(cost[ok & inside], free),
            'free_forbidden': float(np.mean(free >= FORBID_SHARE * bound)) if free.size
            else float('nan'),
            'obstacle_median': _median(peak[ok & inside]),
            'free_median': _median(peak[ok & ~inside])}


def _median(x: np.ndarray) -> float:
    return float(np.median(x)) if x.size else float('nan')
