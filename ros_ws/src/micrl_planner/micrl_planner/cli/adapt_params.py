"""The `adapt` node's ROS parameters as declared: typed, described, read-only unless
adapt_config.LIVE, ranged where adapt_ranges.RANGES says, so that ROS itself refuses a value
of the wrong type or out of range (on the command line, in a params file, or set live).
"""

from __future__ import annotations

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException

from micrl_planner.cli.adapt_config import LIVE, describe
from micrl_planner.cli.adapt_ranges import RANGES, range_text
from micrl_planner.planning.plan import AdaptError


def descriptor(name: str, default) -> ParameterDescriptor:
    """The typed ParameterDescriptor of parameter ``name``: the type of its default, its
    description, read-only unless LIVE, and its range where adapt_ranges.RANGES has one."""
    kind = {bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
            float: ParameterType.PARAMETER_DOUBLE}.get(type(default),
                                                      ParameterType.PARAMETER_STRING)
    desc = ParameterDescriptor(type=kind, description=describe(name),
                               read_only=name not in LIVE)
    if name in RANGES:
        lo, hi, step = RANGES[name]
        if kind == ParameterType.PARAMETER_INTEGER:
            desc.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi),
                                               step=int(step))]
        else:
            desc.floating_point_range = [FloatingPointRange(from_value=float(lo),
                                                            to_value=float(hi), step=step)]
    return desc


def declare(node, name: str, default, from_command_line: bool):
    """Declare parameter ``name`` on ``node`` with ``default`` and return its value; a value
    given on the command line wins (the parameter then shows it: ``from_command_line``).
    AdaptError (one line) for a value of another type or out of range."""
    try:
        return node.declare_parameter(name, default, descriptor(name, default),
                                      ignore_override=from_command_line).value
    except InvalidParameterTypeException:
        raise AdaptError(f'adapt: parameter {name} must be {type(default).__name__}, '
                         f'like its default {default!r}') from None
    except InvalidParameterValueException:
        raise AdaptError(f'adapt: {name} must lie in {range_text(name)}') from None
