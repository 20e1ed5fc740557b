"""Waypoints to a MAVLink autopilot: a global-frame mission with the arena as fence, or setpoints.

Pure Python on top of pymavlink (MAVLink 2, the ``common`` dialect); no ROS. ``adapt``
calls :func:`upload_mission` (or :func:`stream_setpoints`) with the waypoints it publishes
on /planner/path.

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

Frames. ``map`` is ENU with its origin at the arena's lower-left floor corner. The arena's
place on Earth is a :class:`GeoOrigin`: the WGS-84 latitude/longitude (deg) and altitude
(m, AMSL) of that corner, and ``yaw``, the direction of the arena's x axis in degrees
counter-clockwise from east (REP 103; 0: x east, y north).

- map → local ENU (eq. M1): e = x cos ψ − y sin ψ, n = x sin ψ + y cos ψ, u = z.
- local ENU → WGS-84 (eq. M2, :func:`enu_to_geodetic`): the tangent-plane offset added to
  the origin's ECEF position and converted back to latitude, longitude, ellipsoidal height
  (exact, no flat-Earth approximation; checked against pymap3d in the tests).
- Mission items: MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, x = round(1e7 · lat), y = round(1e7 ·
  lon), z = height above the origin (m): the vehicle's home altitude is taken to be the
  arena floor. 1e-7° is ≤ 1.1 cm; a waypoint converts back within 0.02 m.
- Setpoints: SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_LOCAL_NED, (n, e, −u) of eq. M1:
  the autopilot's local origin is taken to be the arena corner (a mocap origin there, or
  the EKF origin at home).

Mission upload (mavlink.io "Mission Protocol", GCS side), for the FENCE and then the
MISSION type: MISSION_COUNT → for each MISSION_REQUEST_INT or MISSION_REQUEST (id 40, what
ArduPilot sends) the item as MISSION_ITEM_INT → MISSION_ACK. What real autopilots do:

- MAV_MISSION_NO_SPACE to the MISSION_COUNT while their storage is not ready (ArduPilot
  for a few seconds after boot): the count is sent again every ``storage_retry_s`` until
  ``storage_wait_s`` has passed, then MavlinkError (one line, with the autopilot's last
  STATUSTEXT).
- ArduPilot (HEARTBEAT autopilot MAV_AUTOPILOT_ARDUPILOTMEGA) keeps home as item 0: a home
  item (the origin, MAV_FRAME_GLOBAL_INT, AMSL) is prepended for it, the waypoints follow
  at seq 1…; other autopilots (PX4) get the waypoints from seq 0.
- MAV_MISSION_INVALID_SEQUENCE during an upload: an item crossed a resent MISSION_COUNT
  (ArduPilot restarts the upload on each count and keeps it open after this NACK, seen at
  speedup 1 right after boot); the upload goes on with the item it requests next.
- Read back (:func:`download`), frames come in their non-INT form (GLOBAL_RELATIVE_ALT = 3
  for 6, GLOBAL = 0 for 5): :func:`item_position` takes either.

The fence is the free arena (drone-centre positions that touch no wall,
drone_sim.arena.ARENA.free_bounds()) as one MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
polygon, counter-clockwise from the lower-left corner, param1 = the vertex count.

When nothing arrives within ``item_timeout_s`` the last message is sent again, at most
``retries`` times in a row; a non-accepting MISSION_ACK or exhausted retries raise
MavlinkError. Every error's text is one line.

(Over ~300 lines, on purpose: the link, the geodetic frame, the fence and the two MAVLink
protocols (mission upload, setpoint stream), each with its handshake and deadlines.)
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
import time

import numpy as np

from drone_sim.arena import ARENA
from drone_sim.errors import MicrlError

log = logging.getLogger(__name__)

#: MAVLink constants used here (common.xml), restated so the pure helpers need no import.
MAV_FRAME_GLOBAL = 0
MAV_FRAME_LOCAL_NED = 1
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
MAV_FRAME_GLOBAL_INT = 5
MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = 6
MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION = 5001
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
_HEARTBEAT_PERIOD_S = 0.5

#: WGS-84 semi-major axis (m) and flattening.
WGS84_A = 6378137.0
WGS84_F = 1.0 / 298.257223563
_E2 = WGS84_F * (2.0 - WGS84_F)


class MavlinkError(MicrlError, RuntimeError):
    """A MAVLink exchange that failed; str() is one line naming the URL and the problem."""

    exit_code = 1


# ----------------------------------------------------------------------------- geodesy
@dataclasses.dataclass(frozen=True)
class GeoOrigin:
    """Where the arena's map origin (lower-left floor corner) is on Earth (module docstring).

    lat, lon: WGS-84 degrees; alt: metres AMSL of the arena floor; yaw: the arena's x axis,
    degrees counter-clockwise from east. The defaults are ArduPilot SITL's usual home
    (47.3977° N, 8.5456° E, 488 m; Zürich) with x east, y north.
    """

    lat: float = 47.3977
    lon: float = 8.5456
    alt: float = 488.0
    yaw: float = 0.0

    def __post_init__(self):
        for name in ('lat', 'lon', 'alt', 'yaw'):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise MavlinkError(f'origin: {name} must be a finite number, got {v!r}')
        if not -89.0 <= self.lat <= 89.0:
            raise MavlinkError(f'origin: lat must lie in [-89, 89] degrees, got {self.lat:g}')
        if not -180.0 <= self.lon <= 180.0:
            raise MavlinkError(f'origin: lon must lie in [-180, 180] degrees, got {self.lon:g}')


def map_to_enu(points, yaw_deg: float = 0.0) -> np.ndarray:
    """Map (K, 3) → local ENU (K, 3) at the origin, eq. M1 (a rotation by yaw about up)."""
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    return np.stack([c * p[:, 0] - s * p[:, 1], s * p[:, 0] + c * p[:, 1], p[:, 2]], axis=1)


def enu_to_map(enu, yaw_deg: float = 0.0) -> np.ndarray:
    """Inverse of eq. M1, (K, 3)."""
    return map_to_enu(enu, -yaw_deg)


def map_to_ned(points, yaw_deg: float = 0.0) -> np.ndarray:
    """Map (K, 3) → local NED (K, 3): (n, e, −u) of eq. M1; yaw 0: (x, y, z) ↦ (y, x, −z)."""
    e = map_to_enu(points, yaw_deg)
    return np.stack([e[:, 1], e[:, 0], -e[:, 2]], axis=1)


def ned_to_map(points, yaw_deg: float = 0.0) -> np.ndarray:
    """Inverse of :func:`map_to_ned`, (K, 3)."""
    q = np.asarray(points, dtype=float).reshape(-1, 3)
    return enu_to_map(np.stack([q[:, 1], q[:, 0], -q[:, 2]], axis=1), yaw_deg)


def geodetic_to_ecef(lat_deg, lon_deg, h) -> np.ndarray:
    """WGS-84 (deg, deg, m ellipsoidal) → ECEF (…, 3) in metres."""
    lat, lon = np.radians(lat_deg), np.radians(lon_deg)
    n = WGS84_A / np.sqrt(1.0 - _E2 * np.sin(lat) ** 2)
    return np.stack([(n + h) * np.cos(lat) * np.cos(lon), (n + h) * np.cos(lat) * np.sin(lon),
                     (n * (1.0 - _E2) + h) * np.sin(lat)], axis=-1)


def ecef_to_geodetic(xyz) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ECEF (…, 3) → WGS-84 (lat deg, lon deg, h m); fixed-point latitude, 8 rounds (< 1e-12°
    near the surface, away from the poles)."""
    q = np.asarray(xyz, dtype=float)
    x, y, z = q[..., 0], q[..., 1], q[..., 2]
    p = np.hypot(x, y)
    lat = np.arctan2(z, p * (1.0 - _E2))
    for _ in range(8):
        n = WGS84_A / np.sqrt(1.0 - _E2 * np.sin(lat) ** 2)
        h = p * np.cos(lat) + z * np.sin(lat) - WGS84_A * np.sqrt(1.0 - _E2 * np.sin(lat) ** 2)
        lat = np.arctan2(z, p * (1.0 - _E2 * n / (n + h)))
    h = p * np.cos(lat) + z * np.sin(lat) - WGS84_A * np.sqrt(1.0 - _E2 * np.sin(lat) ** 2)
    return np.degrees(lat), np.degrees(np.arctan2(y, x)), h


def _enu_basis(origin: GeoOrigin) -> np.ndarray:
    """Rows: the east, north, up unit vectors at the origin in ECEF, (3, 3)."""
    lat, lon = math.radians(origin.lat), math.radians(origin.lon)
    sl, cl, so, co = math.sin(lat), math.cos(lat), math.sin(lon), math.cos(lon)
    return np.array([[-so, co, 0.0], [-sl * co, -sl * so, cl], [cl * co, cl * so, sl]])


def enu_to_geodetic(enu, origin: GeoOrigin) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Local ENU (K, 3) at the origin → WGS-84 (lat deg, lon deg, alt m AMSL), eq. M2."""
    e = np.asarray(enu, dtype=float).reshape(-1, 3)
    ecef = geodetic_to_ecef(origin.lat, origin.lon, origin.alt) + e @ _enu_basis(origin)
    return ecef_to_geodetic(ecef)


def geodetic_to_enu(lat_deg, lon_deg, alt, origin: GeoOrigin) -> np.ndarray:
    """Inverse of eq. M2: WGS-84 (K,) × 3 → local ENU (K, 3) at the origin."""
    ecef = geodetic_to_ecef(np.asarray(lat_deg, float), np.asarray(lon_deg, float),
                            np.asarray(alt, float)).reshape(-1, 3)
    return (ecef - geodetic_to_ecef(origin.lat, origin.lon, origin.alt)) @ _enu_basis(origin).T


def map_to_global(points, origin: GeoOrigin) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Map (K, 3) → (lat deg, lon deg, height above the origin m), eqs. M1 + M2."""
    lat, lon, alt = enu_to_geodetic(map_to_enu(points, origin.yaw), origin)
    return lat, lon, alt - origin.alt


def global_to_map(lat_deg, lon_deg, rel_alt, origin: GeoOrigin) -> np.ndarray:
    """Inverse of :func:`map_to_global`: (K,) × 3 → map (K, 3)."""
    enu = geodetic_to_enu(lat_deg, lon_deg, np.asarray(rel_alt, float) + origin.alt, origin)
    return enu_to_map(enu, origin.yaw)


def fence_polygon() -> np.ndarray:
    """The free arena (ARENA.free_bounds()) as a counter-clockwise polygon in map, (4, 2)."""
    x0, x1, y0, y1 = ARENA.free_bounds()
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])


# ----------------------------------------------------------------------------- items
@dataclasses.dataclass(frozen=True)
class MissionItem:
    """One MISSION_ITEM_INT's fields (global frames: x, y = lat, lon × 1e7, z in m)."""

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
    mission_type: int = MAV_MISSION_TYPE_MISSION

    @classmethod
    def of(cls, msg) -> MissionItem:
        """The item of a received MISSION_ITEM_INT message."""
        return cls(**{f.name: getattr(msg, f.name, 0) for f in dataclasses.fields(cls)})


def _e7(deg) -> list[int]:
    return [int(round(float(v) * DEG_E7)) for v in np.atleast_1d(deg)]


def mission_items(waypoints, origin: GeoOrigin = GeoOrigin(), acceptance_radius: float = 0.1,
                  home: bool = False) -> list[MissionItem]:
    """MAV_CMD_NAV_WAYPOINT items, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, for waypoints (K, 3).

    param1 hold 0 s, param2 acceptance radius (m), param3 pass-through 0, param4 yaw NaN
    (keep heading). ``home``: item 0 is the origin (MAV_FRAME_GLOBAL_INT, z AMSL), as
    ArduPilot expects; the waypoints follow. Raises MavlinkError on NaN/inf or none.
    """
    p = np.asarray(waypoints, dtype=float).reshape(-1, 3)
    if len(p) == 0 or not np.isfinite(p).all():
        raise MavlinkError('waypoints must be a non-empty finite (K, 3) array')
    lat, lon, rel = map_to_global(p, origin)
    xs, ys = _e7(lat), _e7(lon)
    items = []
    if home:
        items.append(MissionItem(
            seq=0, frame=MAV_FRAME_GLOBAL_INT, command=MAV_CMD_NAV_WAYPOINT, current=0,
            autocontinue=1, param1=0.0, param2=0.0, param3=0.0, param4=0.0,
            x=_e7(origin.lat)[0], y=_e7(origin.lon)[0], z=float(origin.alt)))
    for k in range(len(p)):
        items.append(MissionItem(
            seq=len(items), frame=MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            command=MAV_CMD_NAV_WAYPOINT, current=int(k == 0), autocontinue=1, param1=0.0,
            param2=float(acceptance_radius), param3=0.0, param4=float('nan'),
            x=xs[k], y=ys[k], z=float(rel[k])))
    return items


def fence_items(polygon=None, origin: GeoOrigin = GeoOrigin()) -> list[MissionItem]:
    """One inclusion polygon (V, 2) in map (default: :func:`fence_polygon`) as FENCE items:
    MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, MAV_FRAME_GLOBAL_INT, param1 = V."""
    xy = fence_polygon() if polygon is None else np.asarray(polygon, dtype=float).reshape(-1, 2)
    if len(xy) < 3 or not np.isfinite(xy).all():
        raise MavlinkError('a fence polygon needs at least 3 finite vertices')
    lat, lon, _ = map_to_global(np.column_stack([xy, np.zeros(len(xy))]), origin)
    xs, ys = _e7(lat), _e7(lon)
    return [MissionItem(seq=k, frame=MAV_FRAME_GLOBAL_INT,
                        command=MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, current=0,
                        autocontinue=0, param1=float(len(xy)), param2=0.0, param3=0.0,
                        param4=0.0, x=xs[k], y=ys[k], z=0.0,
                        mission_type=MAV_MISSION_TYPE_FENCE)
            for k in range(len(xy))]


def item_position(item: MissionItem, origin: GeoOrigin = GeoOrigin()) -> np.ndarray:
    """An item's position back in map (3,), from its INT or non-INT global frame."""
    if item.frame in RELATIVE_FRAMES:
        rel = float(item.z)
    elif item.frame in ABSOLUTE_FRAMES:
        rel = float(item.z) - origin.alt
    else:
        raise MavlinkError(f'unsupported mission frame {item.frame} in item {item.seq}')
    return global_to_map([item.x / DEG_E7], [item.y / DEG_E7], [rel], origin)[0]


def item_positions(items, origin: GeoOrigin = GeoOrigin()) -> np.ndarray:
    """:func:`item_position` of each item, (K, 3)."""
    return np.array([item_position(it, origin) for it in items]).reshape(-1, 3)


# ----------------------------------------------------------------------------- link
@dataclasses.dataclass(frozen=True)
class MavlinkConfig:
    """How to talk to the autopilot.

    url: a link URL (module docstring); origin: the arena's GeoOrigin; fence: upload the free
    arena as an inclusion fence before the mission; heartbeat_timeout_s: deadline for the
    autopilot's first HEARTBEAT; item_timeout_s: wait for each protocol reply before
    resending; retries: resends in a row before giving up; storage_wait_s: how long
    MAV_MISSION_NO_SPACE is retried (every storage_retry_s); acceptance_radius:
    MAV_CMD_NAV_WAYPOINT param2 (m); setpoint_rate_hz: setpoint stream rate; source_system /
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
    acceptance_radius: float = 0.1
    setpoint_rate_hz: float = 10.0
    source_system: int = 255
    source_component: int = 190

    def __post_init__(self):
        parse_url(self.url)
        if not isinstance(self.origin, GeoOrigin):
            raise MavlinkError(f'{self.url}: origin must be a GeoOrigin')
        for name in ('heartbeat_timeout_s', 'item_timeout_s', 'setpoint_rate_hz',
                     'storage_retry_s'):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise MavlinkError(f'{self.url}: {name} must be a positive number, got {v!r}')
        if not (isinstance(self.storage_wait_s, int | float) and self.storage_wait_s >= 0):
            raise MavlinkError(f'{self.url}: storage_wait_s must be ≥ 0, got '
                               f'{self.storage_wait_s!r}')
        if isinstance(self.retries, bool) or not isinstance(self.retries, int) \
                or self.retries < 0:
            raise MavlinkError(f'{self.url}: retries must be an integer ≥ 0, got '
                               f'{self.retries!r}')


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
        return LinkUrl('serial', device=device, baud=int(baud) if baud else 115200)
    raise MavlinkError(f'{url}: {usage}')


@dataclasses.dataclass(frozen=True)
class UploadResult:
    """What an upload did: the autopilot's ids and kind, the mission and fence items sent,
    resends, NO_SPACE answers waited out, seconds until each ACK."""

    target_system: int
    target_component: int
    autopilot: int
    items: tuple
    fence: tuple
    resends: int
    no_space: int
    mission_s: float
    fence_s: float

    @property
    def home_first(self) -> bool:
        return self.autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA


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

    def send_item(self, it: MissionItem) -> None:
        self.conn.mav.mission_item_int_send(
            self.target_system, self.target_component, it.seq, it.frame, it.command,
            it.current, it.autocontinue, it.param1, it.param2, it.param3, it.param4,
            it.x, it.y, it.z, it.mission_type)

    def result_name(self, code: int) -> str:
        entry = self._mavutil.mavlink.enums['MAV_MISSION_RESULT'].get(code)
        return entry.name if entry is not None else str(code)


def probe(config: MavlinkConfig) -> tuple[int, int]:
    """(system, component) of the autopilot at config.url; MavlinkError if it is silent."""
    with Link(config) as link:
        return link.wait_heartbeat()


@dataclasses.dataclass(frozen=True)
class _Sent:
    resends: int
    no_space: int
    seconds: float


def send_items(link: Link, items, mission_type: int) -> _Sent:
    """Upload ``items`` of ``mission_type`` on a link past its HEARTBEAT (module docstring).

    MavlinkError (one line) when the autopilot rejects them, keeps answering NO_SPACE past
    ``storage_wait_s``, or stops answering for ``retries`` resends.
    """
    cfg, url = link.config, link.config.url
    what = MISSION_TYPES[mission_type]
    ts, tc = link.target_system, link.target_component
    t0 = time.monotonic()

    def send_count():
        link.conn.mav.mission_count_send(ts, tc, len(items), mission_type)

    last = send_count
    last()
    misses = resends = no_space = 0
    requested = False
    while True:
        msg = link.recv(('MISSION_REQUEST_INT', 'MISSION_REQUEST', 'MISSION_ACK'),
                        cfg.item_timeout_s)
        if msg is None:
            misses += 1
            if misses > cfg.retries:
                raise MavlinkError(f'{url}: {what} upload timed out (no reply after '
                                   f'{cfg.retries} resends of {cfg.item_timeout_s:g} s each)')
            resends += 1
            log.warning('%s: no reply, resending (%d/%d)', url, misses, cfg.retries)
            last()
            continue
        if getattr(msg, 'mission_type', 0) != mission_type:
            continue
        misses = 0
        if msg.get_type() == 'MISSION_ACK':
            if msg.type == MAV_MISSION_ACCEPTED:
                if not requested and items:
                    continue  # a stale ACK of an earlier exchange
                log.info('%s: %s of %d items accepted', url, what, len(items))
                return _Sent(resends, no_space, time.monotonic() - t0)
            if msg.type == MAV_MISSION_NO_SPACE and not requested:
                no_space += 1
                waited = time.monotonic() - t0
                if waited + cfg.storage_retry_s > cfg.storage_wait_s:
                    said = f'; it said {link.statustext!r}' if link.statustext else ''
                    raise MavlinkError(f'{url}: autopilot answered the {len(items)}-item {what} '
                                       f'with MAV_MISSION_NO_SPACE for {waited:.1f} s (storage '
                                       f'not ready or too small{said})')
                log.info('%s: %s storage not ready (NO_SPACE), retrying', url, what)
                time.sleep(cfg.storage_retry_s)
                last()
                continue
            if msg.type == MAV_MISSION_INVALID_SEQUENCE and requested:
                # not the item it expected (a request crossed a resent message; ArduPilot
                # keeps the upload open): wait for its next request
                log.info('%s: %s item out of sequence, waiting for the request', url, what)
                continue
            said = f'; it said {link.statustext!r}' if link.statustext else ''
            raise MavlinkError(f'{url}: autopilot rejected the {what} '
                               f'({link.result_name(msg.type)}{said})')
        seq = int(msg.seq)
        if not 0 <= seq < len(items):
            raise MavlinkError(f'{url}: autopilot requested item {seq} of a '
                               f'{len(items)}-item {what}')
        requested = True
        item = items[seq]

        def send_this(item=item):
            link.send_item(item)

        last = send_this
        last()


def upload_mission(config: MavlinkConfig, waypoints) -> UploadResult:
    """Upload the fence (``config.fence``) and then waypoints (K, 3) in map as the mission.

    Returns UploadResult; raises MavlinkError (one line) when the autopilot is silent,
    rejects either, or stops answering for ``retries`` resends.
    """
    mission_items(waypoints, config.origin)  # refuse bad waypoints before any link
    with Link(config) as link:
        link.wait_heartbeat()
        fence = tuple(fence_items(origin=config.origin)) if config.fence else ()
        home = link.autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA
        items = tuple(mission_items(waypoints, config.origin, config.acceptance_radius, home))
        f = send_items(link, fence, MAV_MISSION_TYPE_FENCE) if fence else _Sent(0, 0, 0.0)
        m = send_items(link, items, MAV_MISSION_TYPE_MISSION)
        return UploadResult(link.target_system, link.target_component, link.autopilot,
                            items, fence, f.resends + m.resends, f.no_space + m.no_space,
                            m.seconds, f.seconds)


def receive_items(link: Link, mission_type: int) -> tuple[MissionItem, ...]:
    """Download the stored items of ``mission_type`` on a link past its HEARTBEAT:
    MISSION_REQUEST_LIST → MISSION_COUNT → MISSION_REQUEST_INT (seq) → MISSION_ITEM_INT …
    → our MISSION_ACK. MavlinkError (one line) when the autopilot stops answering."""
    cfg, url = link.config, link.config.url
    what = MISSION_TYPES[mission_type]
    ts, tc = link.target_system, link.target_component
    mav = link.conn.mav

    def ask(send, want):
        for _ in range(cfg.retries + 1):
            send()
            deadline = time.monotonic() + cfg.item_timeout_s
            while (left := deadline - time.monotonic()) > 0:
                msg = link.recv((want, 'MISSION_ACK'), left)
                if msg is None or getattr(msg, 'mission_type', 0) != mission_type:
                    continue
                if msg.get_type() == 'MISSION_ACK':
                    raise MavlinkError(f'{url}: autopilot refused to send its {what} '
                                       f'({link.result_name(msg.type)})')
                return msg
        raise MavlinkError(f'{url}: {what} download timed out ({cfg.retries} resends of '
                           f'{cfg.item_timeout_s:g} s each)')

    count = ask(lambda: mav.mission_request_list_send(ts, tc, mission_type), 'MISSION_COUNT')
    items = []
    for seq in range(int(count.count)):
        while True:
            msg = ask(lambda seq=seq: mav.mission_request_int_send(ts, tc, seq, mission_type),
                      'MISSION_ITEM_INT')
            if int(msg.seq) == seq:
                break
        items.append(MissionItem.of(msg))
    mav.mission_ack_send(ts, tc, MAV_MISSION_ACCEPTED, mission_type)
    return tuple(items)


def download(config: MavlinkConfig, mission_type: int = MAV_MISSION_TYPE_MISSION):
    """The autopilot's stored mission (or fence) items, as read back over a fresh link."""
    with Link(config) as link:
        link.wait_heartbeat()
        return receive_items(link, mission_type)


# ----------------------------------------------------------------------------- setpoints
def setpoint_times(n: int, rate_hz: float) -> np.ndarray:
    """time_boot_ms-style offsets (ms) of n setpoints at rate_hz, shape (n,)."""
    return np.round(np.arange(n) * 1000.0 / rate_hz).astype(np.int64)


def stream_setpoints(config: MavlinkConfig, points, stop=None, on_send=None) -> int:
    """Stream points (N, 3) in map as SET_POSITION_TARGET_LOCAL_NED (map_to_ned) at the rate.

    Position only (POSITION_ONLY_MASK). Waits for the autopilot's HEARTBEAT first; ``stop``
    (a threading.Event, optional) ends the stream early; ``on_send(k, t)`` (optional) is
    called with each setpoint's index and time.monotonic(). Returns the number sent.
    """
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(p) == 0 or not np.isfinite(p).all():
        raise MavlinkError(f'{config.url}: setpoints must be a non-empty finite (N, 3) array')
    ned = map_to_ned(p, config.origin.yaw)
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
