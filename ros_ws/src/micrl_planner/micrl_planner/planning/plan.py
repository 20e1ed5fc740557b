"""The plan the planner sends: the greedy path of an adapted policy, checked and thinned.

    make_plan(policy, start, goal, ...)  Plan: path (T + 1, 3), waypoints (K, 3), reached, contact
    goal_region(demo)                    where the greedy path stops (the layout's goal square, or
                                         the markerless rule of drone_sim.episode.goal_box_of)
    replan_due(pose, plan, goal, ...)    the re-plan rule of the node and of the closed loop
    check_start / check_clear_of         a start the hull fits at, clear of a known obstacle
    occupancy / reward_grid              a learned cost / reward map as OccupancyGrid data

Pure functions and frozen dataclasses: no ROS, no I/O. docs/design.md ("The plan") says
how a plan is made and refused.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from drone_sim.arena import ARENA, headings, obstacle_clearance
from drone_sim.errors import MicrlError
from drone_sim.follow import segment_distances


class AdaptError(MicrlError):
    """Bad input to `adapt`; str() is one line naming the file or option and the problem."""


@dataclasses.dataclass(frozen=True)
class ReplanRule:
    """When the node (and ``evaluate``'s closed loop) plans anew (``replan_due``): off the
    plan by more than ``distance`` (m), at most once per ``period_s``; plans are thinned to
    waypoints within ``tolerance`` (m)."""

    distance: float = 0.5
    period_s: float = 1.0
    tolerance: float = 0.05


def check_start(xy, what: str) -> tuple[float, float]:
    """(x, y) if the hull fits there without touching a wall, else AdaptError."""
    x, y = (float(v) for v in xy)
    x0, x1, y0, y1 = ARENA.free_bounds()
    if not (math.isfinite(x) and math.isfinite(y) and x0 <= x <= x1 and y0 <= y <= y1):
        raise AdaptError(f'adapt: {what} ({x:g}, {y:g}) is outside the free arena '
                         f'x ∈ [{x0:g}, {x1:g}], y ∈ [{y0:g}, {y1:g}]')
    return (x, y)


def check_clear_of(layout, xy, what: str) -> tuple[float, float]:
    """(x, y) if the hull there keeps clear of the layout's obstacle (None: no layout known),
    else AdaptError (one line)."""
    if layout is not None:
        if obstacle_clearance(layout, *xy) <= 0.0:
            x0, x1, y0, y1 = layout.obstacle_box()
            raise AdaptError(f'adapt: {what} ({xy[0]:g}, {xy[1]:g}) puts the hull into the '
                             f"bag's obstacle x ∈ [{x0:g}, {x1:g}], y ∈ [{y0:g}, {y1:g}]")
    return (float(xy[0]), float(xy[1]))


def first_contact(layout, path: np.ndarray, substeps: int = 5):
    """The first point (x, y) along ``path`` (T, ≥2), sampled ``substeps`` times per segment,
    where the hull touches the layout's obstacle; None when it keeps clear (or no layout)."""
    if layout is None or len(path) == 0:
        return None
    pts = np.asarray(path, dtype=float)[:, :2]
    u = np.linspace(0.0, 1.0, substeps, endpoint=False)
    dense = np.vstack([(a + u[:, None] * (b - a)) for a, b in zip(pts[:-1], pts[1:],
                                                                  strict=True)] + [pts[-1:]])
    for x, y in dense:
        if obstacle_clearance(layout, x, y) <= 0.0:
            return (float(x), float(y))
    return None


@dataclasses.dataclass(frozen=True)
class GoalRegion:
    """An axis-aligned goal square (x0, x1, y0, y1); has the ``in_goal`` greedy_path uses."""

    box: tuple[float, float, float, float]

    def goal_box(self) -> tuple[float, float, float, float]:
        return self.box

    def in_goal(self, x: float, y: float) -> bool:
        x0, x1, y0, y1 = self.box
        return x0 <= x <= x1 and y0 <= y <= y1


def goal_region(demo) -> GoalRegion | object:
    """The layout when the demo has one, else the markerless goal rule
    (drone_sim.episode.goal_box_of)."""
    if demo.layout is not None:
        return demo.layout
    from drone_sim.episode import goal_box_of

    return GoalRegion(tuple(float(v) for v in goal_box_of(demo)))


@dataclasses.dataclass(frozen=True)
class Plan:
    """One greedy plan: path (T + 1, 3) of 0.1 m steps, waypoints (K, 3), reached: goal
    entered; contact: the first (x, y) where the hull would touch the known obstacle (such a
    plan is never sent), or None; layout: the known layout it was checked against, or None."""

    path: np.ndarray
    waypoints: np.ndarray
    reached: bool
    contact: tuple[float, float] | None = None
    layout: object = None

    @property
    def flyable(self) -> bool:
        return self.reached and self.contact is None


def make_plan(policy, start_xyz, goal, n_headings: int, tolerance: float,
              layout=None) -> Plan:
    """The greedy path of ``policy`` from start_xyz (3,) to the goal region, thinned, checked
    against the obstacle of ``layout`` when one is known."""
    from micrl_planner.planning.path import greedy_path, thin

    g = greedy_path(policy, np.asarray(start_xyz, dtype=float), goal, n_headings)
    path = settle_in_goal(g.path, goal.goal_box(), n_headings) if g.reached else g.path
    return Plan(path=path, waypoints=thin(path, tolerance), reached=bool(g.reached),
                contact=first_contact(layout, path), layout=layout)


def settle_in_goal(path: np.ndarray, box, n_headings: int, inset: float = ARENA.step,
                   max_steps: int = 3) -> np.ndarray:
    """A path (T + 1, 3) that reached the goal square ``box`` (x0, x1, y0, y1), continued in
    0.1 m steps of the heading set (each the one deepest into the square) until its end lies
    ``inset`` m inside. The greedy path stops at its first lattice point in the goal, which
    may lie on the square's edge, where a vehicle that stops within its acceptance radius of
    the last waypoint (a follower's half step, an autopilot's radius, a controller's settling
    error) can come to rest outside it."""
    x0, x1, y0, y1 = box

    def depth(p):
        return min(p[0] - x0, x1 - p[0], p[1] - y0, y1 - p[1])

    moves = ARENA.step * headings(n_headings)
    out = [np.asarray(p, dtype=float) for p in path]
    for _ in range(max_steps):
        if depth(out[-1]) >= inset - 1e-9:
            break
        out.append(out[-1] + max(moves, key=lambda m: depth(out[-1] + m)))
    return np.array(out)


def distance_to_path(xy, path: np.ndarray) -> float:
    """Horizontal distance (m) from point xy (2,) to the polyline path (T, ≥2)."""
    return float(np.min(segment_distances(xy, path)))


def replan_due(pose, plan: Plan | None, goal, since_s: float, rule: ReplanRule) -> float | None:
    """The re-plan rule, the node's and ``evaluate``'s closed-loop flights' alike: how far
    (m) the pose (≥2,) is off the plan when a new plan is due, else None. Due when the drone
    is outside the goal, ``rule.period_s`` has passed since the last plan, and it is more
    than ``rule.distance`` off the plan's path (inf: no plan yet)."""
    if goal.in_goal(pose[0], pose[1]) or since_s < rule.period_s:
        return None
    off = math.inf if plan is None else distance_to_path(pose, plan.path)
    return off if off > rule.distance else None


def format_waypoints(wps: np.ndarray) -> str:
    return ' '.join(f'({w[0]:.2f}, {w[1]:.2f}, {w[2]:.2f})' for w in wps)


def occupancy(cost: np.ndarray) -> np.ndarray:
    """A learned cost map (ny, nx) (NaN where every move is blocked) as OccupancyGrid data:
    int8 (ny · nx,), row-major from the lower-left cell, 0 for no cost, 100 for the map's
    largest learned cost and for blocked cells (walls)."""
    c = np.asarray(cost, dtype=float)
    top = np.nanmax(c) if np.isfinite(c).any() else 0.0
    scaled = np.where(np.isfinite(c), 100.0 * np.clip(c, 0.0, None) / top if top > 0 else 0.0,
                      100.0)
    return np.round(scaled).astype(np.int8).ravel()



def reward_grid(reward: np.ndarray) -> np.ndarray:
    """A learned reward map (ny, nx) (NaN where every move is blocked) as OccupancyGrid data:
    int8 (ny · nx,), row-major from the lower-left cell, 0 for the map's least reward, 100 for
    its most, −1 (unknown) for blocked cells."""
    r = np.asarray(reward, dtype=float)
    ok = np.isfinite(r)
    lo, hi = (np.min(r[ok]), np.max(r[ok])) if ok.any() else (0.0, 0.0)
    scaled = np.where(ok, 100.0 * (r - lo) / (hi - lo) if hi > lo else 0.0, -1.0)
    return np.round(scaled).astype(np.int8).ravel()
