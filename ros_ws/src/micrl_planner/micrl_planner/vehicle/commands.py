"""Commands to a MAVLink autopilot (COMMAND_LONG → COMMAND_ACK) on a link past its HEARTBEAT:
enable the fence, fly the uploaded mission, and agree on the origin.

    enable_fence(link)     MAV_CMD_DO_FENCE_ENABLE 1
    start_mission(link)    arm, then the mission: ArduPilot GUIDED → arm → AUTO →
                           MAV_CMD_MISSION_START; PX4 arm → MAV_CMD_MISSION_START (it switches
                           to its mission mode itself)
    global_origin(link)    the vehicle's EKF origin (GPS_GLOBAL_ORIGIN), or None
    agree_origin(link)     (the arena corner's NED about that origin, or None; what was done):
                           where the vehicle has no origin, SET_GPS_GLOBAL_ORIGIN to the arena's

The origin: missions are global (the arena's GeoOrigin) and LOCAL_NED setpoints are about the
vehicle's EKF origin, so the two agree only where the arena corner's place about that origin
is known. ``agree_origin`` asks for GPS_GLOBAL_ORIGIN (MAV_CMD_REQUEST_MESSAGE 49, again every
``item_timeout_s`` for ``origin_timeout_s``) and, where one comes, gives the arena corner in
its local NED (geodesy of micrl_planner.vehicle.geo, eq. M2); where none comes (indoors, no
GPS) and ``set_origin``, it sends SET_GPS_GLOBAL_ORIGIN with the arena's GeoOrigin so that a
global mission and fence have a place, and the setpoints keep ``local_offset``.

Each command is sent again every ``item_timeout_s`` until its COMMAND_ACK (IN_PROGRESS is
waited out), for at most ``exchange_timeout_s``; a result other than ACCEPTED is MavlinkError
(one line, with the result's name and the autopilot's last STATUSTEXT). Arming is asked
again until accepted or ``arm_timeout_s`` has passed: an autopilot refuses it until its
position estimate is ready.
"""

from __future__ import annotations

import logging
import time

import numpy as np

from micrl_planner.vehicle.geo import GeoOrigin, geodetic_to_enu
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

#: MAV_CMD_REQUEST_MESSAGE and the message id it asks for here (GPS_GLOBAL_ORIGIN).
MAV_CMD_REQUEST_MESSAGE = 512
GPS_GLOBAL_ORIGIN_ID = 49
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


def global_origin(link: Link) -> GeoOrigin | None:
    """The vehicle's EKF origin as a GeoOrigin (lat, lon, alt AMSL; yaw 0) from its
    GPS_GLOBAL_ORIGIN, asked for until ``origin_timeout_s``; None where none comes."""
    cfg = link.config
    end = time.monotonic() + cfg.origin_timeout_s
    while (left := end - time.monotonic()) > 0:
        link.conn.mav.command_long_send(link.target_system, link.target_component,
                                        MAV_CMD_REQUEST_MESSAGE, 0, GPS_GLOBAL_ORIGIN_ID,
                                        0, 0, 0, 0, 0, 0)
        msg = link.recv(('GPS_GLOBAL_ORIGIN',), min(left, cfg.item_timeout_s))
        if msg is not None:
            return GeoOrigin(lat=msg.latitude * 1e-7, lon=msg.longitude * 1e-7,
                             alt=msg.altitude * 1e-3)
    return None


def set_global_origin(link: Link, origin: GeoOrigin) -> None:
    """SET_GPS_GLOBAL_ORIGIN to ``origin`` (lat, lon, alt AMSL)."""
    link.conn.mav.set_gps_global_origin_send(
        link.target_system, round(origin.lat * 1e7), round(origin.lon * 1e7),
        round(origin.alt * 1e3), int(time.time() * 1e6))


def agree_origin(link: Link) -> tuple[np.ndarray | None, str]:
    """(the arena corner's (north, east, down) about the vehicle's EKF origin, or None where
    the vehicle reports none; what was found or done, for the log): module docstring."""
    cfg = link.config
    ekf = global_origin(link)
    if ekf is not None:
        arena = cfg.origin
        e, n, u = geodetic_to_enu([arena.lat], [arena.lon], [arena.alt], ekf)[0]
        return (np.array([n, e, -u]), f'its EKF origin ({ekf.lat:.7f}, {ekf.lon:.7f}, '
                f'{ekf.alt:.2f} m) puts the arena corner at N {n:.2f}, E {e:.2f}, D {-u:.2f} m')
    if cfg.set_origin:
        set_global_origin(link, cfg.origin)
        return None, ('it has no EKF origin: set it to the arena corner '
                      f'({cfg.origin.lat:.7f}, {cfg.origin.lon:.7f}, {cfg.origin.alt:.2f} m)')
    return None, 'it has no EKF origin (not set: set_origin is off)'
