"""The arena: the one source of truth for geometry, headings, step length and layouts.

Every package (simulator, expert, recorder, planner) imports these values from here; no
other file restates a number of the arena. Pure Python + NumPy: no PyBullet, no ROS.

Frame: ``map``, ENU, origin at the arena's lower-left floor corner, metres
(Appendix B.1 of the paper).
"""

from __future__ import annotations

import dataclasses
import enum
import math

import numpy as np

from drone_sim.errors import MicrlError


@dataclasses.dataclass(frozen=True)
class ArenaSpec:
    """Fixed geometry of the arena: the paper's Vicon room (Appendix B.1)."""

    x_max: float = 7.0
    y_max: float = 12.0
    wall_height: float = 3.0
    altitude: float = 1.0
    start: tuple[float, float] = (3.5, 1.0)
    start_jitter: float = 0.2
    goal_size: float = 1.0
    goal_x_range: tuple[float, float] = (0.5, 6.5)
    goal_y_range: tuple[float, float] = (10.0, 11.0)
    obstacle_size: tuple[float, float] = (3.0, 1.0)
    obstacle_height: float = 2.0
    obstacle_x_range: tuple[float, float] = (0.0, 4.0)
    obstacle_y_range: tuple[float, float] = (4.0, 5.0)
    drone_size: tuple[float, float, float] = (0.515, 0.515, 0.13)
    drone_mass: float = 0.436
    step: float = 0.1
    max_steps: int = 400

    @property
    def half_hull(self) -> float:
        """Half the hull's horizontal side (m): the closest a centre gets to a wall."""
        return self.drone_size[0] / 2.0

    def free_bounds(self) -> tuple[float, float, float, float]:
        """(x_lo, x_hi, y_lo, y_hi) of drone-centre positions that touch no wall."""
        h = self.half_hull
        return (h, self.x_max - h, h, self.y_max - h)

    def inside(self, x: float, y: float) -> bool:
        """True when (x, y) lies on the arena floor (walls included)."""
        return 0.0 <= x <= self.x_max and 0.0 <= y <= self.y_max


ARENA = ArenaSpec()

#: Default number of headings; 16 is the other supported choice.
DEFAULT_N_HEADINGS = 8
SUPPORTED_N_HEADINGS = (8, 16)


def headings(n: int = DEFAULT_N_HEADINGS) -> np.ndarray:
    """Heading set H[a] = (cos, sin, 0) of n evenly spaced angles from +x, shape (n, 3).

    Action a moves the drone exactly ``ARENA.step`` along H[a].
    """
    if n not in SUPPORTED_N_HEADINGS:
        raise ValueError(f'unsupported heading count {n}; choose one of {SUPPORTED_N_HEADINGS}')
    ang = 2.0 * np.pi * np.arange(n) / n
    out = np.stack([np.cos(ang), np.sin(ang), np.zeros(n)], axis=1)
    out[np.abs(out) < 1e-12] = 0.0
    return out


def nearest_heading(direction, n: int = DEFAULT_N_HEADINGS) -> int:
    """Index of the heading closest in angle to a horizontal direction (dx, dy[, dz])."""
    d = np.asarray(direction, dtype=float)
    ang = math.atan2(d[1], d[0]) % (2.0 * math.pi)
    return int(round(ang / (2.0 * math.pi / n))) % n


class Event(enum.StrEnum):
    """Outcome of one step (success, violation, wall, timeout)."""

    NONE = 'none'
    GOAL = 'goal'
    OBSTACLE = 'obstacle'
    WALL = 'wall'
    TIMEOUT = 'timeout'

    @property
    def terminal(self) -> bool:
        return self is not Event.NONE


class LayoutError(MicrlError, ValueError):
    """A layout outside the paper's geometry or without a passable gap."""


@dataclasses.dataclass(frozen=True)
class Layout:
    """One task: goal centre (x, y) and obstacle lower-left corner (x, y), metres."""

    goal: tuple[float, float]
    obstacle: tuple[float, float]

    def __post_init__(self):
        g = tuple(float(v) for v in self.goal)
        o = tuple(float(v) for v in self.obstacle)
        if len(g) != 2 or len(o) != 2 or not all(math.isfinite(v) for v in g + o):
            raise LayoutError(f'layout needs finite (x, y) pairs, got goal={self.goal} '
                              f'obstacle={self.obstacle}')
        object.__setattr__(self, 'goal', g)
        object.__setattr__(self, 'obstacle', o)
        half = ARENA.goal_size / 2.0
        if not (half <= g[0] <= ARENA.x_max - half and half <= g[1] <= ARENA.y_max - half):
            raise LayoutError(f'goal centre {g} puts the goal pad outside the arena')
        ox, oy = o
        w, d = ARENA.obstacle_size
        if not (0.0 <= ox and ox + w <= ARENA.x_max + 1e-9 and 0.0 <= oy
                and oy + d <= ARENA.y_max):
            raise LayoutError(f'obstacle corner {o} puts the obstacle outside the arena')

    def obstacle_box(self) -> tuple[float, float, float, float]:
        """(x_lo, x_hi, y_lo, y_hi) of the obstacle footprint."""
        ox, oy = self.obstacle
        w, d = ARENA.obstacle_size
        return (ox, ox + w, oy, oy + d)

    def goal_box(self) -> tuple[float, float, float, float]:
        """(x_lo, x_hi, y_lo, y_hi) of the goal square."""
        gx, gy = self.goal
        h = ARENA.goal_size / 2.0
        return (gx - h, gx + h, gy - h, gy + h)

    def in_goal(self, x: float, y: float) -> bool:
        """Success test on the drone centre (the drone's centre inside the goal square)."""
        x0, x1, y0, y1 = self.goal_box()
        return x0 <= x <= x1 and y0 <= y <= y1

    def gaps(self) -> tuple[float, float]:
        """Widths (m) of the free gaps left and right of the obstacle."""
        x0, x1, _, _ = self.obstacle_box()
        return (x0, ARENA.x_max - x1)

    def passable_sides(self, clearance: float = 0.0) -> tuple[str, ...]:
        """Sides ('left', 'right') whose gap lets the hull through with ``clearance`` each side."""
        need = ARENA.drone_size[0] + 2.0 * clearance
        sides = zip(('left', 'right'), self.gaps(), strict=True)
        return tuple(side for side, gap in sides if gap > need)

    def check_passable(self, clearance: float = 0.0) -> None:
        if not self.passable_sides(clearance):
            raise LayoutError(f'layout {self} leaves no gap for the {ARENA.drone_size[0]} m hull '
                              f'on either side of the obstacle (gaps {self.gaps()})')

    def to_dict(self) -> dict:
        return {'goal': list(self.goal), 'obstacle': list(self.obstacle)}

    @classmethod
    def from_dict(cls, d: dict) -> 'Layout':
        """The layout of ``to_dict``'s form; LayoutError unless goal and obstacle are each a
        list of two numbers."""
        for key in ('goal', 'obstacle'):
            v = d.get(key) if isinstance(d, dict) else None
            if not (isinstance(v, list | tuple) and len(v) == 2
                    and all(isinstance(x, int | float) and not isinstance(x, bool) for x in v)):
                raise LayoutError(f'{key} must be a list of two numbers [x, y], got {v!r}')
        return cls(goal=tuple(d['goal']), obstacle=tuple(d['obstacle']))

    def same_as(self, other: 'Layout', atol: float = 1e-6) -> bool:
        """Whether ``other`` has this goal and obstacle within ``atol`` metres."""
        return bool(np.allclose(self.goal + self.obstacle, other.goal + other.obstacle,
                                rtol=0.0, atol=atol))


def goal_box_around(x: float, y: float) -> tuple[float, float, float, float]:
    """(x_lo, x_hi, y_lo, y_hi) of the goal-sized square centred on (x, y), shifted into the
    arena: the goal of a flight whose bag holds no layout (drone_sim.episode.goal_box_of)."""
    h = ARENA.goal_size / 2.0
    cx = min(max(float(x), h), ARENA.x_max - h)
    cy = min(max(float(y), h), ARENA.y_max - h)
    return (cx - h, cx + h, cy - h, cy + h)


#: Thickness (m) of the four walls, which stand just outside the floor rectangle.
WALL_THICKNESS = 0.1


def obstacle_clearance(layout: Layout, x: float, y: float) -> float:
    """Hull-obstacle separation (m) with the drone centre at (x, y); <= 0 means contact."""
    h = ARENA.half_hull
    x0, x1, y0, y1 = layout.obstacle_box()
    dx = max(x0 - h - x, 0.0, x - x1 - h)
    dy = max(y0 - h - y, 0.0, y - y1 - h)
    if dx == 0.0 and dy == 0.0:
        return -min(x - (x0 - h), (x1 + h) - x, y - (y0 - h), (y1 + h) - y)
    return math.hypot(dx, dy)


@dataclasses.dataclass(frozen=True)
class Box:
    """One box of the scene: ``name`` ('walls', 'goal' or 'obstacle'), its centre and full
    size (x, y, z) in ``map``, a display colour (RGBA in [0, 1]); ``solid``: a drone touching
    it ends its flight (walls, obstacle), else it is a marking (the goal pad)."""

    name: str
    centre: tuple[float, float, float]
    size: tuple[float, float, float]
    rgba: tuple[float, float, float, float]
    solid: bool = True

    def footprint(self) -> tuple[float, float, float, float]:
        """(x_lo, x_hi, y_lo, y_hi) of the box on the floor."""
        (cx, cy, _), (sx, sy, _) = self.centre, self.size
        return (cx - sx / 2, cx + sx / 2, cy - sy / 2, cy + sy / 2)


def scene(layout: Layout | None = None) -> tuple[Box, ...]:
    """Every box the simulator collides with and every consumer draws: the four walls, then
    (with a layout) the goal pad and the obstacle. The one definition of their geometry."""
    a, t = ARENA, WALL_THICKNESS
    h = a.wall_height
    grey = (0.6, 0.6, 0.6, 0.3)
    out = [Box('walls', (a.x_max / 2, -t / 2, h / 2), (a.x_max, t, h), grey),
           Box('walls', (a.x_max / 2, a.y_max + t / 2, h / 2), (a.x_max, t, h), grey),
           Box('walls', (-t / 2, a.y_max / 2, h / 2), (t, a.y_max, h), grey),
           Box('walls', (a.x_max + t / 2, a.y_max / 2, h / 2), (t, a.y_max, h), grey)]
    if layout is not None:
        gx0, gx1, gy0, gy1 = layout.goal_box()
        ox0, ox1, oy0, oy1 = layout.obstacle_box()
        out.append(Box('goal', ((gx0 + gx1) / 2, (gy0 + gy1) / 2, 0.005),
                       (gx1 - gx0, gy1 - gy0, 0.01), (0.1, 0.8, 0.2, 0.6), solid=False))
        out.append(Box('obstacle', ((ox0 + ox1) / 2, (oy0 + oy1) / 2, a.obstacle_height / 2),
                       (ox1 - ox0, oy1 - oy0, a.obstacle_height), (0.8, 0.2, 0.1, 0.9)))
    return tuple(out)


def sample_layout(rng: np.random.Generator) -> Layout:
    """One layout drawn uniformly over the paper's ranges (Appendix B.1).

    Raises LayoutError when the draw leaves no passable gap (impossible with the default
    ranges, whose two gaps always add up to 4 m, but checked, never assumed).
    """
    a = ARENA
    layout = Layout(goal=(rng.uniform(*a.goal_x_range), rng.uniform(*a.goal_y_range)),
                    obstacle=(rng.uniform(*a.obstacle_x_range),
                              rng.uniform(*a.obstacle_y_range)))
    layout.check_passable()
    return layout


def sample_layouts(n: int, seed: int) -> list[Layout]:
    """n layouts from one seed (deterministic; ``seeds.layout_rng``)."""
    from drone_sim.seeds import layout_rng

    rng = layout_rng(seed)
    return [sample_layout(rng) for _ in range(n)]


def sample_start(rng: np.random.Generator) -> tuple[float, float, float]:
    """A demonstration start: ARENA.start ± start_jitter uniform in x and y, at altitude."""
    a = ARENA
    j = a.start_jitter
    return (a.start[0] + rng.uniform(-j, j), a.start[1] + rng.uniform(-j, j), a.altitude)


#: Region of the 'generalize' evaluation protocol (micrl_planner.cli.evaluate): starts below the
#: obstacle.
GENERALIZE_START_BOX = (0.5, 6.5, 0.5, 3.5)


def sample_generalize_start(rng: np.random.Generator) -> tuple[float, float, float]:
    """A start uniform over x ∈ [0.5, 6.5], y ∈ [0.5, 3.5] at flight altitude."""
    x0, x1, y0, y1 = GENERALIZE_START_BOX
    return (rng.uniform(x0, x1), rng.uniform(y0, y1), ARENA.altitude)
