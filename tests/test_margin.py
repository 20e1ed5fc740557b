"""The planning margin (``methods.plan_margin``, ``AdaptedModel.with_margin``): the vehicle plans
with the learned cost grown by m metres (the largest c within m of each state), like a
costmap's inflation; the learned maps, the solver calls and m = 0 are unchanged."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from drone_sim.arena import Layout
from micrl_planner.learning import solver as sv
from micrl_planner.learning.features import state_features
from micrl_planner.learning.methods import (
    AdaptedModel,
    build_model,
    default_config,
    get,
    load_default_prior,
    plan_margin,
    rebuild,
)
from micrl_planner.learning.prior import margin_offsets

LAYOUT = Layout(goal=(5.0, 10.5), obstacle=(1.0, 4.5))


def model(margin=None) -> AdaptedModel:
    cfg = dict(default_config(fourier=4))
    if margin is not None:
        cfg['plan'] = {'margin': margin}
    theta, omega = build_model(cfg).initial()
    torch.manual_seed(0)
    omega = omega + 0.5 * torch.randn_like(omega)        # a cost that varies over the arena
    return rebuild('micrl', cfg, theta, omega, LAYOUT.goal_box(), 0)


def test_offsets_are_the_lattice_vectors_within_the_margin():
    assert np.array_equal(margin_offsets(0.0), np.zeros((1, 2)))
    off = margin_offsets(0.3)
    assert len(off) == 29 and np.array_equal(off[0], [0.0, 0.0])       # Gauss's circle, r = 3
    assert np.linalg.norm(off, axis=1).max() <= 0.3 + 1e-9
    assert np.allclose(off / 0.1, np.rint(off / 0.1))


def test_the_lattice_and_the_continuous_grown_cost_agree():
    grown = model(0.2)
    lat = grown.model.lattice
    assert torch.allclose(grown._lattice_c(), grown._inflated_c(lat.centres), atol=1e-5)


def test_the_planned_cost_is_the_largest_within_the_margin():
    flat, grown = model(0.0), model(0.2)
    assert model().margin == get('micrl').margin          # the registry's, none in the config
    assert (flat.margin, grown.margin) == (0.0, 0.2)
    states = np.array([[3.0, 3.0, 1.0], [5.5, 7.0, 1.0]])
    lat = flat.model.lattice
    each = torch.stack([flat.model.c(flat.eta, state_features(states[:, :2] + o, lat.heading))
                        for o in margin_offsets(0.2)])        # all inside the free arena
    assert torch.allclose(grown._inflated_c(states), each.amax(0).to(grown.model.F.dtype))
    assert (grown._inflated_c(states) >= flat._inflated_c(states) - 1e-6).all()
    r = grown.model.r(grown.theta, grown.model.F)
    direct = sv.soft_solve(r, grown.cost_weight * grown._inflated_c(lat.centres), grown.task)
    assert torch.allclose(grown.solution.V, direct.V, atol=1e-4)
    assert not np.allclose(flat.policy(states), grown.policy(states), atol=1e-4)
    # what was learned, and what was spent, is unchanged
    assert np.array_equal(flat.cost_map(), grown.cost_map(), equal_nan=True)
    assert flat.solver_calls == grown.solver_calls


def test_the_margin_grows_the_walls_too():
    """Within m of the free arena's edge (the hull within m of a wall) the grown cost is C_c,
    the most a learned cost can be; farther in, the walls change nothing."""
    from drone_sim.arena import ARENA

    flat, grown = model(0.0), model(0.2)
    x_lo, x_hi, y_lo, y_hi = ARENA.free_bounds()
    assert grown.wall_cost == 50.0
    near = np.array([[x_lo + 0.05, 5.0, 1.0], [3.0, y_hi - 0.15, 2.0]])
    assert torch.all(grown._inflated_c(near) == grown.wall_cost)
    assert torch.all(flat._inflated_c(near) < 49.0)           # the learned cost alone
    far = np.array([[x_lo + 0.35, 5.0, 1.0]])
    each = torch.stack([flat.model.c(flat.eta, state_features(far[:, :2] + o,
                                                              flat.model.lattice.heading))
                        for o in margin_offsets(0.2)])
    assert torch.allclose(grown._inflated_c(far), each.amax(0).to(grown.model.F.dtype))
    lat = grown.model.lattice
    band = ((lat.centres[:, 0] < x_lo + 0.2 - 1e-6) | (lat.centres[:, 0] > x_hi - 0.2 + 1e-6)
            | (lat.centres[:, 1] < y_lo + 0.2 - 1e-6) | (lat.centres[:, 1] > y_hi - 0.2 + 1e-6))
    c = grown._lattice_c()
    assert band.any() and torch.all(c[torch.as_tensor(band)] == grown.wall_cost)
    inner = lat.centres[~band]                                # every offset stays inside
    each = torch.stack([flat.model.c(flat.eta, state_features(inner[:, :2] + o, lat.heading))
                        for o in margin_offsets(0.2)])
    assert torch.allclose(c[torch.as_tensor(~band)], each.amax(0).to(c.dtype), atol=1e-5)


def test_with_margin_replans_the_same_networks():
    flat = model(0.0)
    assert flat.with_margin(flat.margin) is flat
    grown = flat.with_margin(0.2)
    again = model(0.2)
    assert grown.margin == 0.2 and grown.solver_calls == flat.solver_calls
    assert torch.equal(grown.solution.V, again.solution.V)
    assert getattr(grown, 'config', None) is flat.config     # what from_params attached
    with pytest.raises(ValueError, match='margin'):
        flat.with_margin(-0.1)


@pytest.mark.parametrize('bad', [-0.1, 1.5, float('nan')])
def test_a_prior_with_a_bad_margin_is_refused(bad):
    shipped = load_default_prior('micrl')
    assert plan_margin(shipped.config, 'micrl') == get('micrl').margin
    assert plan_margin({'plan': {'margin': 0.25}}, 'icrl') == 0.25
    broken = dataclasses.replace(shipped, config=dict(shipped.config, plan={'margin': bad}))
    assert 'planning margin' in broken.problem()


def test_the_margin_sweeps_table_reads_closed_loop_flights(tmp_path):
    """`bench/margin_table.py`: per layout, the share of a method's closed-loop flights that
    reached the goal and that touched the obstacle (its rollouts and other methods ignored);
    a file flown at another margin than its row says is refused."""
    import importlib.util
    import json
    import pathlib

    path = pathlib.Path(__file__).resolve().parents[1] / 'bench' / 'margin_table.py'
    spec = importlib.util.spec_from_file_location('margin_table', path)
    table = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(table)
    ep = [('m', 'a', 'closed-loop', 'goal'), ('m', 'a', 'closed-loop', 'obstacle'),
          ('m', 'a', 'rollout', 'obstacle'), ('m', 'b', 'closed-loop', 'timeout'),
          ('m', 'b', 'closed-loop', 'goal'), ('m', 'b', 'closed-loop', 'goal'),
          ('x', 'b', 'closed-loop', 'obstacle')]
    res = {'margin': 0.1, 'mode': 'dynamic', 'seed': 2, 'methods': {'m': {'closed_spl': 0.5}},
           'episodes': [{'method': m, 'task': t, 'kind': k, 'event': e} for m, t, k, e in ep]}
    (tmp_path / 'r.json').write_text(json.dumps(res))
    out = tmp_path / 'o.json'
    assert table.main(['--row', f'm@0.1={tmp_path / "r.json"}', '--out', str(out)]) == 0
    r = json.loads(out.read_text())['rows']['m']['0.1']
    assert r['tasks'] == ['a', 'b'] and r['sr'] == [0.5, 2 / 3] and r['cvr'] == [0.5, 0.0]
    with pytest.raises(SystemExit):
        table.main(['--row', f'm@0.2={tmp_path / "r.json"}', '--out', str(out)])
