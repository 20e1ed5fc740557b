"""The `adapt` node's nav2_msgs/action/ComputePathToPose server (drone_sim.interfaces
.PLAN_ACTION, Nav2's planner-server name), what a Nav2 client or behaviour tree calls.

    server = serve(node)                           # the ActionServer, or None (logged)
    result = compute_path(node, request, Result)   # a filled Result, never an exception

It plans as the node does and sends nothing to the sinks. The path is the plan's 0.1 m
path in map, then the goal pose itself. A request is answered with Nav2's error codes:

- INVALID_PLANNER: planner_id neither '' nor the node's method;
- TF_ERROR: a goal or start in a frame other than map (this planner does not transform);
- GOAL_OUTSIDE_MAP / START_OUTSIDE_MAP: outside the free arena (the hull against a wall);
- GOAL_OCCUPIED / START_OCCUPIED: the hull in the demonstration's known obstacle;
- NO_VALID_PATH: a goal outside the goal region of the demonstration the reward was learned
  from (the reward says nothing of anywhere else), or a plan that does not reach it or would
  touch the obstacle;
- UNKNOWN: not adapted yet.

The start: ``start`` where ``use_start``, else the latest pose, else the demonstration's.
"""

from __future__ import annotations

import time

import numpy as np

from drone_sim.arena import ARENA
from drone_sim.interfaces import PLAN_ACTION, frame_problem
from micrl_planner.planning.plan import (
    AdaptError,
    check_clear_of,
    check_start,
    first_contact,
    make_plan,
)
from micrl_planner.vehicle.sinks import path_msg


def _fail(result, code: int, message: str):
    result.error_code, result.error_msg = int(code), message
    return result


def _place(pose_stamped, what: str, R, outside: int, occupied: int, layout):
    """(x, y) of a PoseStamped, or (error code, message)."""
    wrong = frame_problem(pose_stamped.header.frame_id)
    if wrong is not None:
        return None, (R.TF_ERROR, f'{what}: {wrong}')
    p = pose_stamped.pose.position
    try:
        xy = check_start((p.x, p.y), what)
    except AdaptError as err:
        return None, (outside, str(err).removeprefix('adapt: '))
    try:
        return check_clear_of(layout, xy, what), None
    except AdaptError as err:
        return None, (occupied, str(err).removeprefix('adapt: '))


def compute_path(node, request, R):
    """The ComputePathToPose Result for ``request`` (module docstring); ``R`` the Result
    type, ``node`` the AdaptNode (its model, goal region, demonstration, pose, config)."""
    t0 = time.perf_counter()
    result = R()
    cfg = node.config
    if node.model is None:
        return _fail(result, R.UNKNOWN, 'not adapted yet')
    if request.planner_id not in ('', cfg.method):
        return _fail(result, R.INVALID_PLANNER, f'planner_id {request.planner_id!r}: this '
                     f"planner is '{cfg.method}' (or '')")
    layout = node.demo.layout
    goal, err = _place(request.goal, 'goal', R, R.GOAL_OUTSIDE_MAP, R.GOAL_OCCUPIED, layout)
    if err is not None:
        return _fail(result, *err)
    if not node.goal.in_goal(*goal):
        x0, x1, y0, y1 = node.goal.goal_box()
        return _fail(result, R.NO_VALID_PATH, f'goal ({goal[0]:g}, {goal[1]:g}) is outside '
                     f'the goal region x ∈ [{x0:g}, {x1:g}], y ∈ [{y0:g}, {y1:g}] of the '
                     'demonstration the reward was learned from')
    if request.use_start:
        start, err = _place(request.start, 'start', R, R.START_OUTSIDE_MAP, R.START_OCCUPIED,
                            layout)
        if err is not None:
            return _fail(result, *err)
    elif node.pose is not None:
        start, err = _place(_stamped(node.pose), 'the latest pose', R, R.START_OUTSIDE_MAP,
                            R.START_OCCUPIED, layout)
        if err is not None:
            return _fail(result, *err)
    else:
        start = tuple(node.demo.states[0][:2])
    plan = make_plan(node.model.policy, np.array([*start, ARENA.altitude]), node.goal,
                     cfg.n_headings, cfg.tolerance, layout)
    path = np.vstack([plan.path, [[goal[0], goal[1], ARENA.altitude]]])
    contact = plan.contact or first_contact(layout, path[-2:])
    if not plan.reached or contact is not None:
        why = (f'the hull would touch the known obstacle at ({contact[0]:.2f}, '
               f'{contact[1]:.2f})' if contact is not None else
               f'the plan from ({start[0]:.2f}, {start[1]:.2f}) does not reach the goal region')
        return _fail(result, R.NO_VALID_PATH, why)
    result.path = path_msg(path, node.get_clock().now().nanoseconds)
    seconds = time.perf_counter() - t0
    result.planning_time.sec = int(seconds)
    result.planning_time.nanosec = int((seconds - int(seconds)) * 1e9)
    result.error_code = R.NONE
    return result


def _stamped(xyz):
    """A PoseStamped in map at xyz (3,)."""
    from drone_sim.ros_msgs import pose_msg

    return pose_msg(float(xyz[0]), float(xyz[1]), float(xyz[2]), 0)


def serve(node):
    """The ComputePathToPose action server of ``node`` (an AdaptNode), or None where
    nav2_msgs is not installed (logged)."""
    try:
        from nav2_msgs.action import ComputePathToPose
    except ImportError:
        node.get_logger().warning(f'no {PLAN_ACTION} action: nav2_msgs is not installed')
        return None
    from rclpy.action import ActionServer

    def execute(handle):
        result = compute_path(node, handle.request, ComputePathToPose.Result)
        if result.error_code == ComputePathToPose.Result.NONE:
            handle.succeed()
        else:
            node.get_logger().warning(f'{PLAN_ACTION}: error {result.error_code}, '
                                      f'{result.error_msg}')
            handle.abort()
        return result
    return ActionServer(node, ComputePathToPose, PLAN_ACTION, execute)
