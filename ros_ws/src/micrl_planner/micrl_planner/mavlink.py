"""Waypoints to a MAVLink autopilot over UDP on 127.0.0.1: mission upload or setpoint stream.

Pure Python on top of pymavlink (MAVLink 2, the ``common`` dialect); no ROS. ``adapt``
calls :func:`upload_mission` (or :func:`stream_setpoints`) with the waypoints it publishes
on /planner/path.

Connection URLs (pymavlink's syntax, loopback only, anything else is refused)::

    udpin:127.0.0.1:PORT    listen on PORT; the autopilot sends to it (a GCS port, 14550)
    udpout:127.0.0.1:PORT   send to the autopilot listening on PORT (SITL, companion links)

Either way this side sends its own GCS HEARTBEAT twice a second while it waits for the
autopilot's HEARTBEAT (so a ``udpout`` peer learns our address), and gives up with
:class:`MavlinkError` when none arrives within ``heartbeat_timeout_s``.

Frames. ``map`` is ENU with its origin at the arena's lower-left floor corner
(x east along the 7 m side, y north along the 12 m side, z up). The autopilot's local
origin is assumed to be that corner (a Vicon/mocap origin placed there) with north = map +y:

- ``frame='ned'`` (default, MAV_FRAME_LOCAL_NED = 1): x_ned = y_map, y_ned = x_map,
  z_ned = −z_map (eq. M1; the map→NED rotation swaps x and y and flips z).
- ``frame='enu'`` (MAV_FRAME_LOCAL_ENU = 4): the map coordinates unchanged.

Mission items are MISSION_ITEM_INT with MAV_CMD_NAV_WAYPOINT; for local frames MAVLink
stores x and y as int32 in units of 1e-4 m (eq. M2: x_int = round(1e4 · x)) and z as a
float in metres. Item 0 is the first waypoint (current = 1); no home item is prepended.
Setpoints are SET_POSITION_TARGET_LOCAL_NED (always MAV_FRAME_LOCAL_NED, eq. M1), position
only.

Mission protocol (upload, GCS side; mavlink.io "Mission Protocol"): MISSION_COUNT →
for each MISSION_REQUEST_INT / MISSION_REQUEST (seq) the autopilot sends, MISSION_ITEM_INT
(seq) → MISSION_ACK. When nothing arrives within ``item_timeout_s`` the last message is
sent again, at most ``retries`` times in a row; a non-accepting MISSION_ACK or exhausted
retries raise MavlinkError. Every error's text is one line.
"""

from __future__ import annotations

import dataclasses
import ipaddress
import logging
import math
import os
import time

import numpy as np

from drone_sim.errors import MicrlError

log = logging.getLogger(__name__)

#: MAVLink constants used here (common.xml), restated so the pure helpers need no import.
MAV_FRAME_LOCAL_NED = 1
MAV_FRAME_LOCAL_ENU = 4
MAV_CMD_NAV_WAYPOINT = 16
MAV_MISSION_ACCEPTED = 0
MAV_MISSION_TYPE_MISSION = 0
MAV_TYPE_GCS = 6
MAV_AUTOPILOT_INVALID = 8
MAV_STATE_ACTIVE = 4
#: SET_POSITION_TARGET_LOCAL_NED type_mask: ignore velocity, acceleration, yaw, yaw rate.
POSITION_ONLY_MASK = 0b0000_1101_1111_1000
#: Local-frame x/y of MISSION_ITEM_INT are int32 metres × 1e4 (eq. M2).
LOCAL_INT_SCALE = 1e4
FRAMES = {'ned': MAV_FRAME_LOCAL_NED, 'enu': MAV_FRAME_LOCAL_ENU}
SCHEMES = ('udpin', 'udpout')
_HEARTBEAT_PERIOD_S = 0.5


class MavlinkError(MicrlError, RuntimeError):
    """A MAVLink exchange that failed; str() is one line naming the URL and the problem."""

    exit_code = 1


@dataclasses.dataclass(frozen=True)
class MavlinkConfig:
    """How to talk to the autopilot.

    url: loopback UDP URL (module docstring); frame: 'ned' or 'enu' for mission items;
    heartbeat_timeout_s: deadline for the autopilot's first HEARTBEAT; item_timeout_s: wait
    for each protocol reply before resending; retries: resends in a row before giving up;
    acceptance_radius: MAV_CMD_NAV_WAYPOINT param2 (m); setpoint_rate_hz: setpoint stream
    rate; source_system / source_component: our MAVLink ids (255 / 190 = a GCS).
    """

    url: str
    frame: str = 'ned'
    heartbeat_timeout_s: float = 5.0
    item_timeout_s: float = 1.0
    retries: int = 5
    acceptance_radius: float = 0.1
    setpoint_rate_hz: float = 10.0
    source_system: int = 255
    source_component: int = 190

    def __post_init__(self):
        parse_url(self.url)
        if self.frame not in FRAMES:
            raise MavlinkError(f'{self.url}: frame must be one of {tuple(FRAMES)}, '
                               f'got {self.frame!r}')
        for name in ('heartbeat_timeout_s', 'item_timeout_s', 'setpoint_rate_hz'):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise MavlinkError(f'{self.url}: {name} must be a positive number, got {v!r}')
        if isinstance(self.retries, bool) or not isinstance(self.retries, int) \
                or self.retries < 0:
            raise MavlinkError(f'{self.url}: retries must be an integer ≥ 0, got '
                               f'{self.retries!r}')


def parse_url(url: str) -> tuple[str, str, int]:
    """(scheme, host, port) of a loopback UDP URL; MavlinkError for anything else."""
    parts = str(url).split(':')
    if len(parts) != 3 or parts[0] not in SCHEMES:
        raise MavlinkError(f'{url}: MAVLink URL must be udpin:127.0.0.1:PORT or '
                           f'udpout:127.0.0.1:PORT')
    scheme, host, port = parts
    try:
        loopback = host == 'localhost' or ipaddress.ip_address(host) == \
            ipaddress.ip_address('127.0.0.1')
    except ValueError:
        loopback = False
    if not loopback:
        raise MavlinkError(f'{url}: only 127.0.0.1 is allowed as MAVLink host, not {host!r}')
    if not port.isdigit() or not 0 < int(port) < 65536:
        raise MavlinkError(f'{url}: bad UDP port {port!r}')
    return scheme, '127.0.0.1', int(port)


def map_to_ned(points) -> np.ndarray:
    """Map (ENU, arena corner origin) → local NED, eq. M1: (x, y, z) ↦ (y, x, −z); (K, 3)."""
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    return np.stack([p[:, 1], p[:, 0], -p[:, 2]], axis=1)


def ned_to_map(points) -> np.ndarray:
    """Inverse of eq. M1 (the same swap and flip); (K, 3)."""
    return map_to_ned(points)


def to_frame(points, frame: str) -> np.ndarray:
    """Map points (K, 3) in the mission frame 'ned' (eq. M1) or 'enu' (identity)."""
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    return map_to_ned(p) if frame == 'ned' else p.copy()


@dataclasses.dataclass(frozen=True)
class MissionItem:
    """One MISSION_ITEM_INT's fields: x, y int32 (1e-4 m, eq. M2), z float (m)."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float


def mission_items(waypoints, frame: str = 'ned',
                  acceptance_radius: float = 0.1) -> list[MissionItem]:
    """MAV_CMD_NAV_WAYPOINT items for waypoints (K, 3) in map, converted to ``frame``.

    param1 hold 0 s, param2 acceptance radius (m), param3 pass-through 0, param4 yaw NaN
    (keep heading). Raises MavlinkError on NaN/inf or an empty list.
    """
    p = np.asarray(waypoints, dtype=float).reshape(-1, 3)
    if len(p) == 0 or not np.isfinite(p).all():
        raise MavlinkError('waypoints must be a non-empty finite (K, 3) array')
    q = to_frame(p, frame)
    return [MissionItem(seq=k, frame=FRAMES[frame], command=MAV_CMD_NAV_WAYPOINT,
                        current=int(k == 0), autocontinue=1, param1=0.0,
                        param2=float(acceptance_radius), param3=0.0, param4=float('nan'),
                        x=int(round(q[k, 0] * LOCAL_INT_SCALE)),
                        y=int(round(q[k, 1] * LOCAL_INT_SCALE)), z=float(q[k, 2]))
            for k in range(len(q))]


def item_position(frame: int, x: int, y: int, z: float) -> np.ndarray:
    """A received MISSION_ITEM_INT's position back in map (inverse of eq. M1/M2), (3,)."""
    q = np.array([x / LOCAL_INT_SCALE, y / LOCAL_INT_SCALE, float(z)])
    if frame == MAV_FRAME_LOCAL_NED:
        return ned_to_map(q)[0]
    if frame == MAV_FRAME_LOCAL_ENU:
        return q
    raise ValueError(f'unsupported mission frame {frame}')


@dataclasses.dataclass(frozen=True)
class UploadResult:
    """What an upload did: the autopilot's ids, the items sent, how many resends it took."""

    target_system: int
    target_component: int
    items: tuple
    resends: int


class Link:
    """A pymavlink UDP connection to one autopilot (context manager).

    ``wait_heartbeat()`` must succeed before anything else is sent to the autopilot.
    """

    def __init__(self, config: MavlinkConfig):
        self.config = config
        scheme, host, port = parse_url(config.url)
        # MAVLink 2 framing (mission_type is a MAVLink 2 extension); pymavlink reads this
        # variable when it loads a dialect.
        os.environ.setdefault('MAVLINK20', '1')
        from pymavlink import mavutil

        mavutil.set_dialect('common')
        self._mavutil = mavutil
        try:
            self.conn = mavutil.mavlink_connection(
                f'{scheme}:{host}:{port}', source_system=config.source_system,
                source_component=config.source_component)
        except OSError as err:
            raise MavlinkError(f'{config.url}: cannot open UDP socket ({err.strerror})') \
                from None
        self.target_system = 0
        self.target_component = 0
        self._last_hb = 0.0

    def __enter__(self) -> Link:
        return self

    def __exit__(self, *exc) -> bool:
        self.close()
        return False

    def close(self) -> None:
        self.conn.close()

    def heartbeat(self, force: bool = False) -> None:
        """Send our GCS HEARTBEAT, at most every 0.5 s unless forced."""
        now = time.monotonic()
        if force or now - self._last_hb >= _HEARTBEAT_PERIOD_S:
            self.conn.mav.heartbeat_send(MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, 0, 0,
                                         MAV_STATE_ACTIVE)
            self._last_hb = now

    def wait_heartbeat(self) -> tuple[int, int]:
        """(system, component) of the first non-GCS HEARTBEAT within the deadline.

        Raises MavlinkError when none arrives within ``heartbeat_timeout_s``.
        """
        deadline = time.monotonic() + self.config.heartbeat_timeout_s
        while True:
            self.heartbeat()
            left = deadline - time.monotonic()
            if left <= 0:
                raise MavlinkError(f'{self.config.url}: no HEARTBEAT from an autopilot within '
                                   f'{self.config.heartbeat_timeout_s:g} s')
            msg = self.conn.recv_match(type='HEARTBEAT', blocking=True,
                                       timeout=min(0.1, left))
            if msg is None or msg.type == MAV_TYPE_GCS \
                    or msg.get_srcSystem() == self.config.source_system:
                continue
            self.target_system, self.target_component = msg.get_srcSystem(), \
                msg.get_srcComponent()
            log.info('%s: autopilot %d/%d', self.config.url, self.target_system,
                     self.target_component)
            return self.target_system, self.target_component

    def recv(self, types, timeout: float):
        """The next message of one of ``types`` from the autopilot within timeout, or None."""
        deadline = time.monotonic() + timeout
        while True:
            self.heartbeat()
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            msg = self.conn.recv_match(type=list(types), blocking=True, timeout=min(0.1, left))
            if msg is not None and msg.get_srcSystem() == self.target_system:
                return msg

    def send_item(self, it: MissionItem) -> None:
        self.conn.mav.mission_item_int_send(
            self.target_system, self.target_component, it.seq, it.frame, it.command,
            it.current, it.autocontinue, it.param1, it.param2, it.param3, it.param4,
            it.x, it.y, it.z, MAV_MISSION_TYPE_MISSION)


def probe(config: MavlinkConfig) -> tuple[int, int]:
    """(system, component) of the autopilot at config.url; MavlinkError if it is silent."""
    with Link(config) as link:
        return link.wait_heartbeat()


def upload_mission(config: MavlinkConfig, waypoints) -> UploadResult:
    """Upload waypoints (K, 3) in map as a mission (module docstring's protocol).

    Returns UploadResult; raises MavlinkError (one line) when the autopilot is silent,
    rejects the mission, or stops answering for ``retries`` resends.
    """
    items = mission_items(waypoints, config.frame, config.acceptance_radius)
    url = config.url
    with Link(config) as link:
        link.wait_heartbeat()
        ts, tc = link.target_system, link.target_component

        def send_count():
            link.conn.mav.mission_count_send(ts, tc, len(items), MAV_MISSION_TYPE_MISSION)

        last = send_count
        last()
        misses = resends = 0
        while True:
            msg = link.recv(('MISSION_REQUEST_INT', 'MISSION_REQUEST', 'MISSION_ACK'),
                            config.item_timeout_s)
            if msg is None:
                misses += 1
                if misses > config.retries:
                    raise MavlinkError(f'{url}: mission upload timed out (no reply after '
                                       f'{config.retries} resends of {config.item_timeout_s:g}'
                                       f' s each)')
                resends += 1
                log.warning('%s: no reply, resending (%d/%d)', url, misses, config.retries)
                last()
                continue
            if getattr(msg, 'mission_type', 0) != MAV_MISSION_TYPE_MISSION:
                continue
            misses = 0
            if msg.get_type() == 'MISSION_ACK':
                if msg.type != MAV_MISSION_ACCEPTED:
                    name = link._mavutil.mavlink.enums['MAV_MISSION_RESULT'].get(msg.type)
                    label = name.name if name is not None else str(msg.type)
                    raise MavlinkError(f'{url}: autopilot rejected the mission ({label})')
                log.info('%s: mission of %d items accepted', url, len(items))
                return UploadResult(ts, tc, tuple(items), resends)
            seq = int(msg.seq)
            if not 0 <= seq < len(items):
                raise MavlinkError(f'{url}: autopilot requested item {seq} of a '
                                   f'{len(items)}-item mission')
            item = items[seq]

            def send_this(item=item):
                link.send_item(item)

            last = send_this
            last()


def setpoint_times(n: int, rate_hz: float) -> np.ndarray:
    """time_boot_ms-style offsets (ms) of n setpoints at rate_hz, shape (n,)."""
    return np.round(np.arange(n) * 1000.0 / rate_hz).astype(np.int64)


def stream_setpoints(config: MavlinkConfig, points, stop=None) -> int:
    """Stream points (N, 3) in map as SET_POSITION_TARGET_LOCAL_NED (eq. M1) at the rate.

    Position only (POSITION_ONLY_MASK). Waits for the autopilot's HEARTBEAT first; ``stop``
    (a threading.Event, optional) ends the stream early. Returns the number of setpoints sent.
    """
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(p) == 0 or not np.isfinite(p).all():
        raise MavlinkError(f'{config.url}: setpoints must be a non-empty finite (N, 3) array')
    ned = map_to_ned(p)
    period = 1.0 / config.setpoint_rate_hz
    with Link(config) as link:
        link.wait_heartbeat()
        t0 = time.monotonic()
        sent = 0
        for k, ms in enumerate(setpoint_times(len(ned), config.setpoint_rate_hz)):
            if stop is not None and stop.is_set():
                break
            link.heartbeat()
            x, y, z = (float(v) for v in ned[k])
            link.conn.mav.set_position_target_local_ned_send(
                int(ms), link.target_system, link.target_component, MAV_FRAME_LOCAL_NED,
                POSITION_ONLY_MASK, x, y, z, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
            sent += 1
            wait = t0 + (k + 1) * period - time.monotonic()
            if wait > 0 and k + 1 < len(ned):
                if stop is not None:
                    stop.wait(wait)
                else:
                    time.sleep(wait)
    return sent
