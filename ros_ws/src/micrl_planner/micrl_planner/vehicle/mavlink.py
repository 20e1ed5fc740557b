"""A MAVLink link to one autopilot: its URL, configuration, HEARTBEAT handshake, messages and
the setpoint stream (SET_POSITION_TARGET_LOCAL_NED along a path at a fixed rate).

Pure Python on top of pymavlink (MAVLink 2, the ``common`` dialect); no ROS. The mission
protocol on top of it is micrl_planner.vehicle.mission; the frames, micrl_planner.vehicle.geo.

Links (pymavlink's connection URLs; any host, the tests use 127.0.0.1 only)::

    udpin:HOST:PORT     listen on PORT; the autopilot sends to it (a GCS port: 0.0.0.0:14550)
    udpout:HOST:PORT    send to an autopilot listening on PORT (companion links)
    tcp:HOST:PORT       connect to an autopilot's TCP port (ArduPilot SITL: 127.0.0.1:5760)
    tcpin:HOST:PORT     listen for the autopilot's TCP connection
    DEVICE[,BAUD]       a serial port, e.g. /dev/ttyACM0,115200 (default 115200 baud; needs
                        pyserial)

This side sends its own GCS HEARTBEAT twice a second while it waits for the autopilot's
HEARTBEAT (so a ``udpout`` peer learns our address), and gives up with :class:`MavlinkError`
(one line) when none arrives within ``heartbeat_timeout_s``.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
import stat
import time

import numpy as np

from drone_sim.errors import MicrlError
from micrl_planner.vehicle.geo import GeoError, GeoOrigin, LocalPlacement

log = logging.getLogger(__name__)

#: MAVLink constants used here (common.xml), restated so the pure helpers need no import.
MAV_FRAME_GLOBAL = 0
MAV_FRAME_LOCAL_NED = 1
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
MAV_FRAME_GLOBAL_INT = 5
MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = 6
MAV_FRAME_MISSION = 2
MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_LOITER_UNLIM = 17
MAV_CMD_NAV_RETURN_TO_LAUNCH = 20
MAV_CMD_NAV_LAND = 21
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_DO_CHANGE_SPEED = 178
MAV_CMD_DO_FENCE_ENABLE = 207
MAV_CMD_MISSION_START = 300
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION = 5001
MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION = 5002
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_IN_PROGRESS = 5
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MISSION_ACCEPTED = 0
MAV_MISSION_NO_SPACE = 4
MAV_MISSION_INVALID_SEQUENCE = 13
MAV_MISSION_TYPE_MISSION = 0
MAV_MISSION_TYPE_FENCE = 1
MAV_TYPE_GCS = 6
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_INVALID = 8
MAV_STATE_ACTIVE = 4
#: SET_POSITION_TARGET_LOCAL_NED type_mask: ignore velocity, acceleration, yaw, yaw rate.
POSITION_ONLY_MASK = 0b0000_1101_1111_1000
#: Global-frame x/y of MISSION_ITEM_INT are degrees × 1e7.
DEG_E7 = 1e7
#: Frames whose z is relative to home, and those whose z is AMSL (INT and non-INT forms).
RELATIVE_FRAMES = (MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
ABSOLUTE_FRAMES = (MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_INT)
MISSION_TYPES = {MAV_MISSION_TYPE_MISSION: 'mission', MAV_MISSION_TYPE_FENCE: 'fence'}
NET_SCHEMES = ('udpin', 'udpout', 'tcp', 'tcpin')
#: What a mission may end with (MavlinkConfig.mission_end).
MISSION_ENDS = ('land', 'rtl', 'loiter', 'none')
#: The fastest mission ground speed (m/s) asked of the autopilot in a 7 x 12 m arena.
MAX_MISSION_SPEED = 5.0
_HEARTBEAT_PERIOD_S = 0.5


class MavlinkError(MicrlError, RuntimeError):
    """A MAVLink exchange that failed; str() is one line naming the URL and the problem."""

    exit_code = 1


@dataclasses.dataclass(frozen=True)
class MavlinkConfig:
    """How to talk to the autopilot.

    url: a link URL (module docstring); origin: the arena's GeoOrigin; fence: upload the free
    arena as an inclusion fence before the mission; heartbeat_timeout_s: deadline for the
    autopilot's first HEARTBEAT; item_timeout_s: wait for each protocol reply before
    resending; retries: resends in a row before giving up; storage_wait_s: how long
    MAV_MISSION_NO_SPACE is retried (every storage_retry_s); exchange_timeout_s: the deadline
    of one whole upload or download (per mission type), which no reply of the peer extends;
    takeoff: a MAV_CMD_NAV_TAKEOFF to the first waypoint's height opens the mission;
    mission_speed: a MAV_CMD_DO_CHANGE_SPEED to this ground speed (m/s; 0: the autopilot's
    own) follows; mission_end: what the mission ends with, one of MISSION_ENDS (land at the
    last waypoint, return to launch, loiter there, or nothing); start: after the upload, arm
    and fly it (micrl_planner.vehicle.commands.start_mission), waiting up to arm_timeout_s
    for the autopilot to accept the arming; acceptance_radius:
    MAV_CMD_NAV_WAYPOINT param2 (m); setpoint_rate_hz: setpoint stream rate; local_offset:
    the arena corner's (north, east, down) about the autopilot's EKF origin, where LOCAL_NED
    setpoints are (``placement``), where the vehicle reports no GPS_GLOBAL_ORIGIN within
    origin_timeout_s (micrl_planner.vehicle.commands.agree_origin); set_origin: send the
    arena's origin to a vehicle that has none; source_system /
    source_component: our MAVLink ids (255 / 190 = a GCS).
    """

    url: str
    origin: GeoOrigin = GeoOrigin()
    fence: bool = True
    heartbeat_timeout_s: float = 5.0
    item_timeout_s: float = 1.0
    retries: int = 5
    storage_wait_s: float = 10.0
    storage_retry_s: float = 0.5
    exchange_timeout_s: float = 30.0
    takeoff: bool = True
    mission_speed: float = 1.0
    mission_end: str = 'land'
    start: bool = False
    arm_timeout_s: float = 60.0
    acceptance_radius: float = 0.1
    setpoint_rate_hz: float = 10.0
    local_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    origin_timeout_s: float = 2.0
    set_origin: bool = True
    source_system: int = 255
    source_component: int = 190

    def __post_init__(self):
        parse_url(self.url)
        if not isinstance(self.origin, GeoOrigin):
            raise MavlinkError(f'{self.url}: origin must be a GeoOrigin')
        for name in ('heartbeat_timeout_s', 'item_timeout_s', 'setpoint_rate_hz',
                     'origin_timeout_s',
                     'storage_retry_s', 'exchange_timeout_s', 'arm_timeout_s'):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise MavlinkError(f'{self.url}: {name} must be a positive number, got {v!r}')
        if not (isinstance(self.storage_wait_s, int | float) and self.storage_wait_s >= 0):
            raise MavlinkError(f'{self.url}: storage_wait_s must be ≥ 0, got '
                               f'{self.storage_wait_s!r}')
        if self.mission_end not in MISSION_ENDS:
            raise MavlinkError(f'{self.url}: mission_end must be one of '
                               f'{", ".join(MISSION_ENDS)}, got {self.mission_end!r}')
        if not (isinstance(self.mission_speed, int | float)
                and 0 <= self.mission_speed <= MAX_MISSION_SPEED):
            raise MavlinkError(f'{self.url}: mission_speed must lie in [0, '
                               f'{MAX_MISSION_SPEED:g}] m/s, got {self.mission_speed!r}')
        if isinstance(self.retries, bool) or not isinstance(self.retries, int) \
                or self.retries < 0:
            raise MavlinkError(f'{self.url}: retries must be an integer ≥ 0, got '
                               f'{self.retries!r}')
        try:
            self.placement()
        except (GeoError, TypeError, ValueError) as err:
            raise MavlinkError(f'{self.url}: local_offset {self.local_offset!r}: {err}') from None

    def placement(self) -> LocalPlacement:
        """The arena's LocalPlacement about the autopilot's EKF origin (local_offset, and the
        origin's yaw)."""
        return LocalPlacement(*self.local_offset, yaw=self.origin.yaw)


@dataclasses.dataclass(frozen=True)
class LinkUrl:
    """A parsed link URL: scheme one of NET_SCHEMES or 'serial'; host and port, or the
    serial device and baud rate."""

    scheme: str
    host: str = ''
    port: int = 0
    device: str = ''
    baud: int = 115200

    @property
    def pymavlink(self) -> str:
        return self.device if self.scheme == 'serial' else f'{self.scheme}:{self.host}:{self.port}'


def parse_url(url: str) -> LinkUrl:
    """The LinkUrl of ``url`` (module docstring's forms); MavlinkError (one line) otherwise."""
    text = str(url).strip()
    usage = ('MAVLink URL must be udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, '
             'tcpin:HOST:PORT or a serial DEVICE[,BAUD]')
    scheme = text.split(':', 1)[0]
    if scheme in NET_SCHEMES:
        parts = text.split(':')
        if len(parts) != 3 or not parts[1]:
            raise MavlinkError(f'{url}: {usage}')
        _, host, port = parts
        if not port.isdigit() or not 0 < int(port) < 65536:
            raise MavlinkError(f'{url}: bad port {port!r}')
        return LinkUrl(scheme, host=host, port=int(port))
    if text.startswith('/') or text.upper().startswith('COM'):
        device, _, baud = text.partition(',')
        if baud and (not baud.isdigit() or int(baud) <= 0):
            raise MavlinkError(f'{url}: bad baud rate {baud!r}')
        if os.path.exists(device) and not stat.S_ISCHR(os.stat(device).st_mode):
            raise MavlinkError(f'{url}: {device} is not a serial device (a character device '
                               'such as /dev/ttyACM0)')
        return LinkUrl('serial', device=device, baud=int(baud) if baud else 115200)
    raise MavlinkError(f'{url}: {usage}')


class Link:
    """A pymavlink connection to one autopilot (context manager).

    ``wait_heartbeat()`` must succeed before anything else is sent to the autopilot.
    """

    def __init__(self, config: MavlinkConfig):
        self.config = config
        url = parse_url(config.url)
        # MAVLink 2 framing (mission_type is a MAVLink 2 extension); pymavlink reads this
        # variable when it loads a dialect.
        os.environ.setdefault('MAVLINK20', '1')
        from pymavlink import mavutil

        mavutil.set_dialect('common')
        self._mavutil = mavutil
        kw = {'source_system': config.source_system,
              'source_component': config.source_component}
        if url.scheme == 'tcp':
            kw['retries'] = 0           # one connect attempt: a refused port fails at once
        if url.scheme == 'serial':
            kw['baud'] = url.baud
            try:
                import serial  # noqa: F401  (pymavlink's serial links need pyserial)
            except ImportError:
                raise MavlinkError(f'{config.url}: serial links need pyserial '
                                   f'(pip install pyserial)') from None
        try:
            self.conn = mavutil.mavlink_connection(url.pymavlink, **kw)
        except OSError as err:
            why = err.strerror or ' '.join(str(err).split()) or type(err).__name__
            raise MavlinkError(f'{config.url}: cannot open the link ({why})') from None
        self.target_system = 0
        self.target_component = 0
        self.autopilot = MAV_AUTOPILOT_INVALID
        self.statustext = ''
        self._last_hb = 0.0

    def __enter__(self) -> Link:
        return self

    def __exit__(self, *exc) -> bool:
        self.close()
        return False

    def close(self) -> None:
        try:
            self.conn.close()
        except (OSError, AttributeError):
            pass

    def heartbeat(self, force: bool = False) -> None:
        """Send our GCS HEARTBEAT, at most every 0.5 s unless forced."""
        now = time.monotonic()
        if force or now - self._last_hb >= _HEARTBEAT_PERIOD_S:
            self.conn.mav.heartbeat_send(MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, 0, 0,
                                         MAV_STATE_ACTIVE)
            self._last_hb = now

    def _recv_match(self, types, timeout: float):
        try:
            return self.conn.recv_match(type=types, blocking=True, timeout=timeout)
        except OSError as err:
            raise MavlinkError(f'{self.config.url}: link lost ({err.strerror or err})') \
                from None

    def wait_heartbeat(self) -> tuple[int, int]:
        """(system, component) of the first autopilot HEARTBEAT within the deadline.

        Raises MavlinkError when none arrives within ``heartbeat_timeout_s``.
        """
        deadline = time.monotonic() + self.config.heartbeat_timeout_s
        while True:
            self.heartbeat()
            left = deadline - time.monotonic()
            if left <= 0:
                raise MavlinkError(f'{self.config.url}: no HEARTBEAT from an autopilot within '
                                   f'{self.config.heartbeat_timeout_s:g} s')
            msg = self._recv_match(['HEARTBEAT'], min(0.1, left))
            if msg is None or msg.type == MAV_TYPE_GCS or msg.autopilot == MAV_AUTOPILOT_INVALID \
                    or msg.get_srcSystem() == self.config.source_system:
                continue
            self.target_system, self.target_component = msg.get_srcSystem(), \
                msg.get_srcComponent()
            self.autopilot = int(msg.autopilot)
            log.info('%s: autopilot %d/%d (MAV_AUTOPILOT %d)', self.config.url,
                     self.target_system, self.target_component, self.autopilot)
            return self.target_system, self.target_component

    def recv(self, types, timeout: float):
        """The next message of one of ``types`` from the autopilot within timeout, or None.

        STATUSTEXTs seen meanwhile are kept (the last one in ``statustext``)."""
        deadline = time.monotonic() + timeout
        want = [*types, 'STATUSTEXT']
        while True:
            self.heartbeat()
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            msg = self._recv_match(want, min(0.1, left))
            if msg is None or msg.get_srcSystem() != self.target_system:
                continue
            if msg.get_type() == 'STATUSTEXT':
                self.statustext = str(msg.text).strip()
                log.info('%s: autopilot says %r', self.config.url, self.statustext)
                if 'STATUSTEXT' not in types:
                    continue
            return msg

    def send_item(self, it) -> None:
        """Send ``it`` (a micrl_planner.vehicle.mission.MissionItem) as MISSION_ITEM_INT."""
        self.conn.mav.mission_item_int_send(
            self.target_system, self.target_component, it.seq, it.frame, it.command,
            it.current, it.autocontinue, it.param1, it.param2, it.param3, it.param4,
            it.x, it.y, it.z, it.mission_type)

    def result_name(self, code: int, enum: str = 'MAV_MISSION_RESULT') -> str:
        """The name of ``code`` in the MAVLink ``enum`` (MAV_MISSION_RESULT, MAV_RESULT)."""
        entry = self._mavutil.mavlink.enums[enum].get(code)
        return entry.name if entry is not None else str(code)


def probe(config: MavlinkConfig) -> tuple[int, int]:
    """(system, component) of the autopilot at config.url; MavlinkError if it is silent."""
    with Link(config) as link:
        return link.wait_heartbeat()


def setpoint_times(n: int, rate_hz: float) -> np.ndarray:
    """time_boot_ms-style offsets (ms) of n setpoints at rate_hz, shape (n,)."""
    return np.round(np.arange(n) * 1000.0 / rate_hz).astype(np.int64)


def send_setpoint(link: Link, time_boot_ms: int, ned) -> None:
    """One position-only SET_POSITION_TARGET_LOCAL_NED to ``ned`` (3,) on a link past its
    HEARTBEAT."""
    x, y, z = (float(v) for v in ned)
    link.conn.mav.set_position_target_local_ned_send(
        int(time_boot_ms), link.target_system, link.target_component, MAV_FRAME_LOCAL_NED,
        POSITION_ONLY_MASK, x, y, z, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def stream_setpoints(config: MavlinkConfig, points, stop=None, on_send=None) -> int:
    """Stream points (N, 3) in map as SET_POSITION_TARGET_LOCAL_NED (``config.placement``) at
    the rate.

    Position only (POSITION_ONLY_MASK). Waits for the autopilot's HEARTBEAT first; ``stop``
    (a threading.Event, optional) ends the stream early; ``on_send(k, t)`` (optional) is
    called with each setpoint's index and time.monotonic(). Returns the number sent.
    """
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(p) == 0 or not np.isfinite(p).all():
        raise MavlinkError(f'{config.url}: setpoints must be a non-empty finite (N, 3) array')
    ned = config.placement().to_ned(p)
    period = 1.0 / config.setpoint_rate_hz
    with Link(config) as link:
        link.wait_heartbeat()
        t0 = time.monotonic()
        sent = 0
        for k, ms in enumerate(setpoint_times(len(ned), config.setpoint_rate_hz)):
            if stop is not None and stop.is_set():
                break
            link.heartbeat()
            send_setpoint(link, int(ms), ned[k])
            if on_send is not None:
                on_send(k, time.monotonic())
            sent += 1
            wait = t0 + (k + 1) * period - time.monotonic()
            if wait > 0 and k + 1 < len(ned):
                if stop is not None:
                    stop.wait(wait)
                else:
                    time.sleep(wait)
    return sent
