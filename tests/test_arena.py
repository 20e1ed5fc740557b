"""The arena's source of truth: headings, layouts, samplers (no PyBullet, no ROS)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drone_sim.arena import (
    ARENA,
    GENERALIZE_START_BOX,
    Event,
    Layout,
    LayoutError,
    headings,
    nearest_heading,
    sample_generalize_start,
    sample_layouts,
    sample_start,
)


@pytest.mark.parametrize('n', [8, 16])
def test_headings_are_unit_evenly_spaced_and_level(n):
    h = headings(n)
    assert h.shape == (n, 3)
    np.testing.assert_allclose(np.linalg.norm(h, axis=1), 1.0, atol=1e-12)
    assert np.all(h[:, 2] == 0.0)
    ang = np.arctan2(h[:, 1], h[:, 0]) % (2 * np.pi)
    np.testing.assert_allclose(np.diff(ang), 2 * np.pi / n, atol=1e-12)
    np.testing.assert_allclose(h[0], [1.0, 0.0, 0.0])
    assert np.abs(h.sum(axis=0)).max() < 1e-12  # symmetric set


@pytest.mark.parametrize('n', [8, 16])
def test_nearest_heading_inverts_headings(n):
    h = headings(n)
    for a in range(n):
        assert nearest_heading(h[a], n) == a
        assert nearest_heading(3.7 * h[a], n) == a
    # halfway between two headings rounds to one of them
    mid = h[0] + h[1]
    assert nearest_heading(mid, n) in (0, 1)


def test_unsupported_heading_count_is_refused():
    with pytest.raises(ValueError, match='unsupported heading count'):
        headings(12)


def test_layout_geometry():
    lay = Layout(goal=(2.0, 10.5), obstacle=(1.0, 4.5))
    w, d = ARENA.obstacle_size
    assert lay.obstacle_box() == (1.0, 1.0 + w, 4.5, 4.5 + d)
    g = ARENA.goal_size / 2
    assert lay.goal_box() == (2.0 - g, 2.0 + g, 10.5 - g, 10.5 + g)
    assert lay.in_goal(2.0, 10.5) and lay.in_goal(2.0 + g, 10.5)
    assert not lay.in_goal(2.0 + g + 1e-6, 10.5)
    assert lay.gaps() == pytest.approx((1.0, ARENA.x_max - 1.0 - w))
    assert Layout.from_dict(lay.to_dict()) == lay


def test_passable_sides_follow_the_hull_width():
    hull = ARENA.drone_size[0]
    lay = Layout(goal=(3.5, 10.5), obstacle=(hull - 0.01, 4.0))  # left gap too narrow
    assert lay.passable_sides() == ('right',)
    assert Layout(goal=(3.5, 10.5), obstacle=(2.0, 4.0)).passable_sides() == ('left', 'right')
    # a wide clearance can close a side that the bare hull passes
    assert 'left' not in Layout(goal=(3.5, 10.5), obstacle=(1.0, 4.0)).passable_sides(0.3)


@pytest.mark.parametrize('goal,obstacle', [
    ((0.2, 10.5), (1.0, 4.0)),          # goal pad sticks out of the arena
    ((3.5, 11.8), (1.0, 4.0)),
    ((3.5, 10.5), (4.5, 4.0)),          # obstacle past the right wall
    ((3.5, 10.5), (-0.1, 4.0)),
    ((math.nan, 10.5), (1.0, 4.0)),
])
def test_bad_layouts_are_refused(goal, obstacle):
    with pytest.raises(LayoutError):
        Layout(goal=goal, obstacle=obstacle)


def test_layout_is_frozen():
    lay = Layout(goal=(3.5, 10.5), obstacle=(1.0, 4.0))
    with pytest.raises(AttributeError):
        lay.goal = (1.0, 1.0)


def test_sampled_layouts_cover_the_paper_ranges_and_are_seeded():
    lays = sample_layouts(300, seed=7)
    assert lays == sample_layouts(300, seed=7)
    assert lays != sample_layouts(300, seed=8)
    g = np.array([lay.goal for lay in lays])
    o = np.array([lay.obstacle for lay in lays])
    a = ARENA
    assert g[:, 0].min() >= a.goal_x_range[0] and g[:, 0].max() <= a.goal_x_range[1]
    assert g[:, 1].min() >= a.goal_y_range[0] and g[:, 1].max() <= a.goal_y_range[1]
    assert o[:, 0].min() >= a.obstacle_x_range[0] and o[:, 0].max() <= a.obstacle_x_range[1]
    assert o[:, 1].min() >= a.obstacle_y_range[0] and o[:, 1].max() <= a.obstacle_y_range[1]
    # uniform draws spread over most of each range
    assert np.ptp(g[:, 0]) > 0.9 * np.diff(a.goal_x_range)[0]
    assert np.ptp(o[:, 0]) > 0.9 * np.diff(a.obstacle_x_range)[0]
    assert all(lay.passable_sides() for lay in lays)


def test_a_layout_without_a_gap_is_reported():
    lay = Layout(goal=(3.5, 10.5), obstacle=(2.0, 4.0))  # two gaps of 2 m
    lay.check_passable(clearance=0.7)                     # 0.515 + 1.4 < 2: passes
    with pytest.raises(LayoutError, match='no gap'):
        lay.check_passable(clearance=0.8)                 # 0.515 + 1.6 > 2: closed


def test_start_samplers_stay_in_their_boxes_and_are_seeded():
    rng = np.random.default_rng(3)
    s = np.array([sample_start(rng) for _ in range(500)])
    a = ARENA
    assert np.all(np.abs(s[:, 0] - a.start[0]) <= a.start_jitter)
    assert np.all(np.abs(s[:, 1] - a.start[1]) <= a.start_jitter)
    assert np.all(s[:, 2] == a.altitude)
    assert np.ptp(s[:, 0]) > 1.5 * a.start_jitter
    x0, x1, y0, y1 = GENERALIZE_START_BOX
    g = np.array([sample_generalize_start(rng) for _ in range(500)])
    assert g[:, 0].min() >= x0 and g[:, 0].max() <= x1
    assert g[:, 1].min() >= y0 and g[:, 1].max() <= y1
    r1 = [sample_start(np.random.default_rng(11)) for _ in range(2)]
    assert r1[0] == r1[1]


def test_events():
    assert not Event.NONE.terminal
    assert all(e.terminal for e in (Event.GOAL, Event.OBSTACLE, Event.WALL, Event.TIMEOUT))
    assert Event('obstacle') is Event.OBSTACLE and str(Event.GOAL) == 'goal'
