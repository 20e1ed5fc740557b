"""Commands to a MAVLink autopilot (COMMAND_LONG → COMMAND_ACK) on a link past its HEARTBEAT:
enable the fence, and fly the uploaded mission.

    enable_fence(link)     MAV_CMD_DO_FENCE_ENABLE 1
    start_mission(link)    arm, then the mission: ArduPilot GUIDED → arm → AUTO →
                           MAV_CMD_MISSION_START; PX4 arm → MAV_CMD_MISSION_START (it switches
                           to its mission mode itself)

Each command is sent again every ``item_timeout_s`` until its COMMAND_ACK (IN_PROGRESS is
waited out), for at most ``exchange_timeout_s``; a result other than ACCEPTED is MavlinkError
(one line, with the result's name and the autopilot's last STATUSTEXT). Arming is asked
again until accepted or ``arm_timeout_s`` has passed: an autopilot refuses it until its
position estimate is ready.
"""

from __future__ import annotations

import logging
import time

from micrl_planner.vehicle.mavlink import (
    MAV_AUTOPILOT_ARDUPILOTMEGA,
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_DO_FENCE_ENABLE,
    MAV_CMD_DO_SET_MODE,
    MAV_CMD_MISSION_START,
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_IN_PROGRESS,
    Link,
    MavlinkError,
)

log = logging.getLogger(__name__)

#: ArduCopter's custom modes (its HEARTBEAT custom_mode).
ARDUCOPTER_AUTO = 3
ARDUCOPTER_GUIDED = 4
COMMAND_NAMES = {MAV_CMD_COMPONENT_ARM_DISARM: 'arming', MAV_CMD_DO_FENCE_ENABLE: 'fence enable',
                 MAV_CMD_DO_SET_MODE: 'mode change', MAV_CMD_MISSION_START: 'mission start'}


def command(link: Link, cmd: int, *params: float) -> int:
    """Send COMMAND_LONG ``cmd`` (up to 7 params) until its COMMAND_ACK; its result.

    MavlinkError when no final ACK arrives within ``exchange_timeout_s``."""
    cfg = link.config
    end = time.monotonic() + cfg.exchange_timeout_s
    p = [float(v) for v in (*params, 0, 0, 0, 0, 0, 0, 0)][:7]
    confirmation = 0
    while time.monotonic() < end:
        link.conn.mav.command_long_send(link.target_system, link.target_component, cmd,
                                        confirmation, *p)
        confirmation = min(confirmation + 1, 255)
        wait_end = min(end, time.monotonic() + cfg.item_timeout_s)
        while (left := wait_end - time.monotonic()) > 0:
            msg = link.recv(('COMMAND_ACK',), left)
            if msg is None or msg.command != cmd:
                continue
            if msg.result == MAV_RESULT_IN_PROGRESS:
                wait_end = end
                continue
            return int(msg.result)
    raise MavlinkError(f'{cfg.url}: no answer to the {COMMAND_NAMES.get(cmd, cmd)} command '
                       f'within {cfg.exchange_timeout_s:g} s')


def _accepted(link: Link, cmd: int, *params: float) -> None:
    result = command(link, cmd, *params)
    if result != MAV_RESULT_ACCEPTED:
        said = f'; it said {link.statustext!r}' if link.statustext else ''
        name = link.result_name(result, 'MAV_RESULT')
        raise MavlinkError(f'{link.config.url}: autopilot refused the '
                           f'{COMMAND_NAMES.get(cmd, cmd)} ({name}{said})')


def enable_fence(link: Link) -> None:
    """MAV_CMD_DO_FENCE_ENABLE 1: the uploaded fence is enforced (MavlinkError if refused)."""
    _accepted(link, MAV_CMD_DO_FENCE_ENABLE, 1)
    log.info('%s: fence enabled', link.config.url)


def arm(link: Link) -> float:
    """Arm, asking again until accepted or ``arm_timeout_s``; the seconds it took."""
    cfg, t0 = link.config, time.monotonic()
    while True:
        result = command(link, MAV_CMD_COMPONENT_ARM_DISARM, 1)
        if result == MAV_RESULT_ACCEPTED:
            return time.monotonic() - t0
        if time.monotonic() - t0 > cfg.arm_timeout_s:
            said = f'; it said {link.statustext!r}' if link.statustext else ''
            name = link.result_name(result, 'MAV_RESULT')
            raise MavlinkError(f'{cfg.url}: autopilot would not arm within '
                               f'{cfg.arm_timeout_s:g} s ({name}{said})')
        time.sleep(min(1.0, cfg.item_timeout_s))


def start_mission(link: Link) -> None:
    """Arm and fly the uploaded mission from its first item (module docstring)."""
    ardupilot = link.autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA
    if ardupilot:
        _accepted(link, MAV_CMD_DO_SET_MODE, MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                  ARDUCOPTER_GUIDED)
    took = arm(link)
    if ardupilot:
        _accepted(link, MAV_CMD_DO_SET_MODE, MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, ARDUCOPTER_AUTO)
    _accepted(link, MAV_CMD_MISSION_START, 0, 0)
    log.info('%s: armed after %.1f s; mission started', link.config.url, took)
