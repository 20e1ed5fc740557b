"""What `adapt` reports on /diagnostics (diagnostic_msgs/DiagnosticArray, once a second): one
status, 'adapt: planner', from a plain snapshot of the node (``PlannerState``).

Level (DiagnosticStatus): ERROR when a sink failed (an upload refused, a lost link) or the
autopilot's last HEARTBEAT on the setpoint link is older than ``mavlink_timeout_s``; WARN when
the last plan does not reach the goal or was refused, or no pose has come for longer than
``pose_timeout_s`` after one did; OK otherwise. The values: the method and its adaptation,
the last plan's verdict, the pose's and the HEARTBEAT's age (s; 'none' before the first).
"""

from __future__ import annotations

import dataclasses

OK, WARN, ERROR = 0, 1, 2
NAME = 'adapt: planner'


@dataclasses.dataclass(frozen=True)
class PlannerState:
    """A snapshot of the node: plan is 'none', 'reaches the goal', 'does not reach the goal'
    or 'refused (obstacle contact)'; ages in seconds, None before the first."""

    method: str
    solver_calls: int
    adapt_s: float
    plan: str
    pose_age_s: float | None
    pose_timeout_s: float
    heartbeat_age_s: float | None
    heartbeat_timeout_s: float
    sink_failed: bool


def status(s: PlannerState) -> tuple[int, str, list[tuple[str, str]]]:
    """(level, message, [(key, value)]) of the snapshot (module docstring)."""
    def age(v):
        return 'none' if v is None else f'{v:.2f}'

    values = [('method', s.method), ('solver calls', str(s.solver_calls)),
              ('adaptation (s)', f'{s.adapt_s:.2f}'), ('last plan', s.plan),
              ('pose age (s)', age(s.pose_age_s)),
              ('autopilot heartbeat age (s)', age(s.heartbeat_age_s))]
    if s.sink_failed:
        return ERROR, 'a plan could not be delivered (see the log)', values
    if s.heartbeat_age_s is not None and s.heartbeat_age_s > s.heartbeat_timeout_s:
        return ERROR, f'no HEARTBEAT from the autopilot for {s.heartbeat_age_s:.1f} s', values
    if s.plan in ('does not reach the goal', 'refused (obstacle contact)'):
        return WARN, f'the last plan {s.plan}', values
    if s.pose_age_s is not None and s.pose_age_s > s.pose_timeout_s:
        return WARN, f'no pose for {s.pose_age_s:.1f} s', values
    return OK, 'planning' if s.plan != 'none' else 'adapted, no plan yet', values
