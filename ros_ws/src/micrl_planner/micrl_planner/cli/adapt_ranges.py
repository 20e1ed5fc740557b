"""The ranges of the `adapt` node's numeric parameters: one table for the ROS parameter
descriptors (micrl_planner.cli.adapt_params) and AdaptConfig's own check
(micrl_planner.cli.adapt_config) alike. Pure Python.
"""

from __future__ import annotations

from micrl_planner.learning.settings import MAX_BUDGET, MAX_MARGIN
from micrl_planner.vehicle.mavlink import MAX_MISSION_SPEED

#: The closed range of each numeric parameter that has one: its ROS parameter descriptor's
#: range (a set outside it is refused by ROS itself) and AdaptConfig's check alike; a step of
#: 0 is any value. n_headings steps by 8: 8 or 16.
RANGES: dict[str, tuple[float, float, float]] = {
    'budget': (0, MAX_BUDGET, 1), 'first_budget': (0, MAX_BUDGET, 1),
    'seed': (0, 2**32 - 1, 1), 'n_headings': (8, 16, 8),
    'margin': (-1.0, MAX_MARGIN, 0.0), 'replan_distance': (0.0, 20.0, 0.0),
    'replan_period_s': (0.0, 3600.0, 0.0), 'tolerance': (0.0, 10.0, 0.0),
    'pose_timeout_s': (0.0, 3600.0, 0.0), 'linger_s': (0.0, 3600.0, 0.0),
    'mavlink_timeout_s': (0.0, 3600.0, 0.0), 'mavlink_exchange_s': (0.0, 3600.0, 0.0),
    'mavlink_rate_hz': (0.0, 100.0, 0.0), 'mavlink_speed': (0.0, MAX_MISSION_SPEED, 0.0),
    'px4_rate_hz': (2.0, 100.0, 0.0),
}


def range_problem(name: str, value) -> str | None:
    """Why ``value`` is outside RANGES[name] (one line), or None where it is inside (or
    ``name`` has no range)."""
    if name not in RANGES or isinstance(value, bool) or not isinstance(value, int | float):
        return None
    lo, hi, _ = RANGES[name]
    if lo <= value <= hi:
        return None
    return f'{name} must lie in {range_text(name)}, got {value!r}'


def range_text(name: str) -> str:
    """RANGES[name] as '[lo, hi]'."""
    return '[{}, {}]'.format(*(f'{v:g}' if isinstance(v, float) else str(v)
                               for v in RANGES[name][:2]))
