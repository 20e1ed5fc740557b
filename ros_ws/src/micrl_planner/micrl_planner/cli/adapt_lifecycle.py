"""The `adapt` node's lifecycle (REP 2003's managed node states), for a launch system that
sequences the nodes: with ``lifecycle:=true`` the node starts unconfigured and waits.

- configure: load the bag and the prior, open the sinks, adapt (AdaptNode.prepare); a bad
  input or a silent autopilot is logged in one line and the node stays unconfigured.
- activate: plan from ``start``, else the latest pose, else the demonstration start, and send
  it; from then on, re-plan as the unmanaged node does.
- deactivate: stop commanding: no plan is sent, and a setpoint stream stops
  (vehicle.sinks PlanSink.pause: the vehicle's own loss-of-setpoint rule takes over); the
  adaptation stays, so activate plans again at once.
- cleanup: forget the adaptation (configure adapts again); shutdown: close the sinks and end
  the process (exit 0, or 1 where a sink failed).

Without ``lifecycle`` the node runs the same steps itself (micrl_planner.cli.adapt) and then
passes through configure and activate, so `ros2 lifecycle get /adapt` reports active and
the transitions above still apply. The services are rclpy's (``~/change_state``,
``~/get_state``, ...).
"""

from __future__ import annotations

import math

import numpy as np
from rclpy.lifecycle import LifecycleNodeMixin, TransitionCallbackReturn

from drone_sim.arena import ARENA
from drone_sim.errors import MicrlError

SUCCESS = TransitionCallbackReturn.SUCCESS
FAILURE = TransitionCallbackReturn.FAILURE


class AdaptLifecycle(LifecycleNodeMixin):
    """The transitions of micrl_planner.cli.adapt_node.AdaptNode (module docstring); it
    keeps ``active``, which gates every plan the node sends."""

    active = False

    def on_configure(self, state) -> TransitionCallbackReturn:
        if self.model is not None:        # prepared before the transition (unmanaged)
            return SUCCESS
        try:
            self.prepare()
        except MicrlError as err:         # bad input (AdaptError), a silent autopilot
            self.get_logger().error(f'not configured: {err}')
            self.model = None
            for sink in self.sinks:
                sink.pause()
            return FAILURE
        return SUCCESS

    def on_activate(self, state) -> TransitionCallbackReturn:
        if self.active:                   # planned before the transition (unmanaged)
            return SUCCESS
        cfg = self.config
        try:
            start, why = ((np.array([*cfg.start, ARENA.altitude]), '--start')
                          if cfg.start is not None else self._plan_start('activated'))
        except MicrlError as err:
            self.get_logger().error(f'not activated: {err}')
            return FAILURE
        self.active = True
        self.first_plan = self.replan(start, why)
        self.schedule_refinement()
        return SUCCESS

    def on_deactivate(self, state) -> TransitionCallbackReturn:
        self.active = False
        for sink in self.sinks:
            sink.pause()
        self.get_logger().info('deactivated: no plan is sent until activated again')
        return SUCCESS

    def on_cleanup(self, state) -> TransitionCallbackReturn:
        self.active = False
        for sink in self.sinks:
            sink.pause()
        self.model = self.plan = self._refining = None
        self._last_plan_t = -math.inf
        return SUCCESS

    def on_shutdown(self, state) -> TransitionCallbackReturn:
        self.active = False
        for sink in self.sinks:
            sink.close()
        # after the transition's reply has gone: the executor then returns and the node ends
        self.create_timer(0.2, self.context.try_shutdown)
        return SUCCESS
