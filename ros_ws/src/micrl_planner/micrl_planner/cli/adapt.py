"""`adapt`: one demonstration bag + a prior → adapted reward/cost → waypoints to sim or MAVLink.

    adapt BAG [--prior PATH] [--method NAME] [--start X,Y] [--mavlink URL] [--once] ...

The console script: parses the options (micrl_planner.cli.adapt_config, before rclpy or
torch loads), then runs the node 'adapt' (micrl_planner.cli.adapt_node.AdaptNode), which
loads the bag, adapts the prior, and hands each plan to its sinks (micrl_planner.vehicle.sinks).
docs/design.md ("adapt") gives the start and goal rules, re-planning and the exit status:
0 a plan reaching the goal was published (and sent), 1 it does not reach the goal or
crosses the known obstacle, or a sink failed, 2 bad input (one line on stderr).
"""

from __future__ import annotations

import sys

from drone_sim.cli import split_ros_args
from micrl_planner.cli.adapt_config import AdaptError, parse_start, parser


def main(argv=None) -> int:
    """Console script; ``argv``: the arguments after the command (``micrl adapt`` passes them).

    The options are parsed (and ``--help`` answered) before rclpy or torch is imported.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        own, ros_args = split_ros_args(argv)
        options = vars(parser().parse_args(own))
        parse_start(options.get('start', ''))
    except AdaptError as err:
        print(err, file=sys.stderr)
        return 2
    import logging

    import rclpy

    from drone_sim.nodes import run_node
    from micrl_planner.cli.adapt_node import AdaptNode

    logging.basicConfig(level=logging.WARNING)

    def start():
        node = AdaptNode(options)
        try:
            if node.config.lifecycle:       # a managed node: a launch system configures it
                node.get_logger().info('unconfigured: waiting for configure')
                return node
            node.prepare()
            node.first_plan = node.replan(*node.first_start())
            node.schedule_refinement()
            node.trigger_configure()        # the lifecycle state says what the node does
            node.trigger_activate()
        except BaseException:
            node.destroy_node()
            raise
        return node

    def spin(node) -> int:
        if node.config.once:
            node.linger()
            return 0 if node.first_plan.flyable and not node.failed else 1
        rclpy.spin(node)
        return 1 if node.failed else 0

    # a bad input (AdaptError): exit 2; a sink that cannot open (a silent autopilot): exit 1
    return run_node('adapt', start, ros_args, errors=(), spin=spin, interrupt_callbacks=True)


if __name__ == '__main__':
    sys.exit(main())
