"""Missions to a MAVLink autopilot: waypoints as MISSION_ITEM_INTs in a global frame, the free
arena as an inclusion fence and the known obstacle as an exclusion zone, and the mission
protocol's upload and read back (GCS side).

- Mission items: MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, x = round(1e7 · lat), y = round(1e7 ·
  lon), z = height above the origin (m): the vehicle's home altitude is taken to be the
  arena floor. 1e-7° is ≤ 1.1 cm. The mission a pilot would fly (``MavlinkConfig``): a
  take-off to the first waypoint's height, a ground speed, the waypoints, an end action
  (land at the last waypoint, return to launch, loiter, or none).
- Upload (mavlink.io "Mission Protocol"), for the FENCE and then the MISSION type:
  MISSION_COUNT → for each MISSION_REQUEST_INT or MISSION_REQUEST the item as
  MISSION_ITEM_INT → MISSION_ACK. NO_SPACE is waited out, ArduPilot's home item 0 is
  prepended, INVALID_SEQUENCE resumes with the item requested next; docs/design.md
  ("MAVLink missions") says why each rule is there.
- The fence is the free arena (drone_sim.arena.ARENA.free_bounds()) as one
  MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION polygon, counter-clockwise from the lower-left
  corner, param1 = the vertex count; where the layout is known, the obstacle grown by the
  hull's half size follows as a MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION polygon (both are
  limits on the drone's centre). Once uploaded the fence is enabled (MAV_CMD_DO_FENCE_ENABLE).

When nothing arrives within ``item_timeout_s`` the last message is sent again, at most
``retries`` times in a row; a non-accepting MISSION_ACK, exhausted retries, or an exchange
still open after ``exchange_timeout_s`` (a peer that keeps requesting, acknowledging or talking
about another mission type) raise MavlinkError (one line).
"""

from __future__ import annotations

import dataclasses
import logging
import time

import numpy as np

from drone_sim.arena import ARENA
from micrl_planner.vehicle.geo import GeoOrigin, global_to_map, map_to_global
from micrl_planner.vehicle.mavlink import (
    ABSOLUTE_FRAMES,
    DEG_E7,
    MAV_AUTOPILOT_ARDUPILOTMEGA,
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
    MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_LOITER_UNLIM,
    MAV_CMD_NAV_RETURN_TO_LAUNCH,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL_INT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    MAV_FRAME_MISSION,
    MAV_MISSION_ACCEPTED,
    MAV_MISSION_INVALID_SEQUENCE,
    MAV_MISSION_NO_SPACE,
    MAV_MISSION_TYPE_FENCE,
    MAV_MISSION_TYPE_MISSION,
    MISSION_ENDS,
    MISSION_TYPES,
    RELATIVE_FRAMES,
    Link,
    MavlinkConfig,
    MavlinkError,
)

log = logging.getLogger(__name__)
_ORIGIN = GeoOrigin()


def fence_polygon() -> np.ndarray:
    """The free arena (ARENA.free_bounds()) as a counter-clockwise polygon in map, (4, 2)."""
    x0, x1, y0, y1 = ARENA.free_bounds()
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])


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


def _global_item(seq, command, frame, x, y, z, p1=0.0, p2=0.0, p3=0.0, p4=0.0,
                 current=0, mission_type=MAV_MISSION_TYPE_MISSION) -> MissionItem:
    return MissionItem(seq=seq, frame=frame, command=command, current=current, autocontinue=1,
                       param1=float(p1), param2=float(p2), param3=float(p3), param4=float(p4),
                       x=int(x), y=int(y), z=float(z), mission_type=mission_type)


def mission_items(waypoints, origin: GeoOrigin = _ORIGIN, acceptance_radius: float = 0.1,
                  home: bool = False, takeoff: bool = False, speed: float = 0.0,
                  end: str = 'none') -> list[MissionItem]:
    """The mission of waypoints (K, 3): MAV_CMD_NAV_WAYPOINT items in
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, param1 hold 0 s, param2 acceptance radius (m), param3
    pass-through 0, param4 yaw NaN (keep heading).

    ``home``: item 0 is the origin (MAV_FRAME_GLOBAL_INT, z AMSL), as ArduPilot expects.
    ``takeoff``: a MAV_CMD_NAV_TAKEOFF above the first waypoint to its height comes first;
    ``speed`` > 0: then a MAV_CMD_DO_CHANGE_SPEED (ground speed, m/s); ``end``: after the
    waypoints, 'land' (MAV_CMD_NAV_LAND at the last one), 'rtl'
    (MAV_CMD_NAV_RETURN_TO_LAUNCH), 'loiter' (MAV_CMD_NAV_LOITER_UNLIM there) or 'none'.
    Raises MavlinkError on NaN/inf or no waypoints.
    """
    p = np.asarray(waypoints, dtype=float).reshape(-1, 3)
    if len(p) == 0 or not np.isfinite(p).all():
        raise MavlinkError('waypoints must be a non-empty finite (K, 3) array')
    if end not in MISSION_ENDS:
        raise MavlinkError(f'mission end must be one of {", ".join(MISSION_ENDS)}')
    lat, lon, rel = map_to_global(p, origin)
    xs, ys = _e7(lat), _e7(lon)
    rel_frame, items = MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, []

    def add(command, frame, x, y, z, *params):
        items.append(_global_item(len(items), command, frame, x, y, z, *params,
                                  current=int(len(items) == int(home))))

    if home:
        add(MAV_CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL_INT, _e7(origin.lat)[0],
            _e7(origin.lon)[0], origin.alt)
    if takeoff:
        add(MAV_CMD_NAV_TAKEOFF, rel_frame, xs[0], ys[0], rel[0], 0.0, 0.0, 0.0, float('nan'))
    if speed > 0:
        add(MAV_CMD_DO_CHANGE_SPEED, MAV_FRAME_MISSION, 0, 0, 0.0, 1.0, speed, -1.0)
    for k in range(len(p)):
        add(MAV_CMD_NAV_WAYPOINT, rel_frame, xs[k], ys[k], rel[k], 0.0, acceptance_radius,
            0.0, float('nan'))
    if end == 'land':
        add(MAV_CMD_NAV_LAND, rel_frame, xs[-1], ys[-1], 0.0, 0.0, 0.0, 0.0, float('nan'))
    elif end == 'rtl':
        add(MAV_CMD_NAV_RETURN_TO_LAUNCH, MAV_FRAME_MISSION, 0, 0, 0.0)
    elif end == 'loiter':
        add(MAV_CMD_NAV_LOITER_UNLIM, rel_frame, xs[-1], ys[-1], rel[-1], 0.0, 0.0, 0.0,
            float('nan'))
    return items


def waypoint_items(items) -> list[MissionItem]:
    """The MAV_CMD_NAV_WAYPOINT items of a mission in a relative frame (``mission_items``'
    waypoints, as sent or read back: no home, take-off or end item)."""
    return [it for it in items if it.command == MAV_CMD_NAV_WAYPOINT
            and it.frame in RELATIVE_FRAMES]


def obstacle_polygon(layout) -> np.ndarray:
    """Where the drone's centre may not go near the layout's obstacle: the obstacle grown by
    the hull's half size, counter-clockwise, (4, 2) in map."""
    x0, x1, y0, y1 = layout.obstacle_box()
    h = ARENA.half_hull
    return np.array([[x0 - h, y0 - h], [x1 + h, y0 - h], [x1 + h, y1 + h], [x0 - h, y1 + h]])


def fence_items(polygon=None, origin: GeoOrigin = _ORIGIN, exclusions=()) -> list[MissionItem]:
    """One inclusion polygon (V, 2) in map (default: :func:`fence_polygon`), then each of
    ``exclusions`` (polygons (V, 2)), as FENCE items: MAV_CMD_NAV_FENCE_POLYGON_VERTEX_
    INCLUSION / _EXCLUSION, MAV_FRAME_GLOBAL_INT, param1 = the polygon's vertex count."""
    polygons = [(fence_polygon() if polygon is None else polygon,
                 MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION)]
    polygons += [(e, MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION) for e in exclusions]
    items = []
    for poly, command in polygons:
        xy = np.asarray(poly, dtype=float).reshape(-1, 2)
        if len(xy) < 3 or not np.isfinite(xy).all():
            raise MavlinkError('a fence polygon needs at least 3 finite vertices')
        lat, lon, _ = map_to_global(np.column_stack([xy, np.zeros(len(xy))]), origin)
        for x, y in zip(_e7(lat), _e7(lon), strict=True):
            items.append(dataclasses.replace(
                _global_item(len(items), command, MAV_FRAME_GLOBAL_INT, x, y, 0.0, len(xy),
                             mission_type=MAV_MISSION_TYPE_FENCE), autocontinue=0))
    return items


def item_position(item: MissionItem, origin: GeoOrigin = _ORIGIN) -> np.ndarray:
    """An item's position back in map (3,), from its INT or non-INT global frame."""
    if item.frame in RELATIVE_FRAMES:
        rel = float(item.z)
    elif item.frame in ABSOLUTE_FRAMES:
        rel = float(item.z) - origin.alt
    else:
        raise MavlinkError(f'unsupported mission frame {item.frame} in item {item.seq}')
    return global_to_map([item.x / DEG_E7], [item.y / DEG_E7], [rel], origin)[0]


def item_positions(items, origin: GeoOrigin = _ORIGIN) -> np.ndarray:
    """:func:`item_position` of each item, (K, 3)."""
    return np.array([item_position(it, origin) for it in items]).reshape(-1, 3)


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


class _Deadline:
    """The end of one exchange: ``wait()`` is the next reply's wait, never past the end;
    ``check()`` raises MavlinkError once the end has passed."""

    def __init__(self, link: Link, what: str):
        self.cfg, self.what = link.config, what
        self.end = time.monotonic() + link.config.exchange_timeout_s
        self.replies = 0

    def wait(self, timeout: float) -> float:
        self.check()
        return max(0.0, min(timeout, self.end - time.monotonic()))

    def check(self) -> None:
        if time.monotonic() >= self.end:
            raise MavlinkError(f'{self.cfg.url}: {self.what} not finished within the '
                               f'{self.cfg.exchange_timeout_s:g} s deadline ({self.replies} '
                               f'replies from the autopilot without completing it)')


@dataclasses.dataclass(frozen=True)
class _Sent:
    resends: int
    no_space: int
    seconds: float


def send_items(link: Link, items, mission_type: int) -> _Sent:
    """Upload ``items`` of ``mission_type`` on a link past its HEARTBEAT (module docstring).

    MavlinkError (one line) when the autopilot rejects them, keeps answering NO_SPACE past
    ``storage_wait_s``, stops answering for ``retries`` resends, or has not accepted them
    within ``exchange_timeout_s``.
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
    deadline = _Deadline(link, f'{what} upload')
    while True:
        msg = link.recv(('MISSION_REQUEST_INT', 'MISSION_REQUEST', 'MISSION_ACK'),
                        deadline.wait(cfg.item_timeout_s))
        if msg is None:
            deadline.check()
            misses += 1
            if misses > cfg.retries:
                raise MavlinkError(f'{url}: {what} upload timed out (no reply after '
                                   f'{cfg.retries} resends of {cfg.item_timeout_s:g} s each)')
            resends += 1
            log.warning('%s: no reply, resending (%d/%d)', url, misses, cfg.retries)
            last()
            continue
        deadline.replies += 1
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
                time.sleep(deadline.wait(cfg.storage_retry_s))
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


def upload_mission(config: MavlinkConfig, waypoints, layout=None) -> UploadResult:
    """Upload the fence (``config.fence``: the free arena, and ``layout``'s obstacle as an
    exclusion zone when one is known), enable it, then waypoints (K, 3) in map as the mission
    ``config`` describes (take-off, speed, end action); with ``config.start``, fly it.

    Returns UploadResult; raises MavlinkError (one line) when the autopilot is silent,
    rejects any of it, or stops answering for ``retries`` resends.
    """
    from micrl_planner.vehicle.commands import enable_fence, start_mission

    mission_items(waypoints, config.origin)  # refuse bad waypoints before any link
    exclusions = [obstacle_polygon(layout)] if layout is not None else []
    with Link(config) as link:
        link.wait_heartbeat()
        fence = tuple(fence_items(origin=config.origin, exclusions=exclusions)) \
            if config.fence else ()
        home = link.autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA
        items = tuple(mission_items(waypoints, config.origin, config.acceptance_radius, home,
                                    config.takeoff, config.mission_speed, config.mission_end))
        f = _Sent(0, 0, 0.0)
        if fence:
            try:
                f = send_items(link, fence, MAV_MISSION_TYPE_FENCE)
            except MavlinkError as err:
                raise MavlinkError(f'{err} (fence=false, --no-fence, sends the mission '
                                   'without one)') from None
            enable_fence(link)
        m = send_items(link, items, MAV_MISSION_TYPE_MISSION)
        if config.start:
            start_mission(link)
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
    deadline = _Deadline(link, f'{what} download')

    def ask(send, want):
        for _ in range(cfg.retries + 1):
            send()
            end = time.monotonic() + deadline.wait(cfg.item_timeout_s)
            while (left := end - time.monotonic()) > 0:
                msg = link.recv((want, 'MISSION_ACK'), left)
                if msg is not None:
                    deadline.replies += 1
                if msg is None or getattr(msg, 'mission_type', 0) != mission_type:
                    continue
                if msg.get_type() == 'MISSION_ACK':
                    raise MavlinkError(f'{url}: autopilot refused to send its {what} '
                                       f'({link.result_name(msg.type)})')
                return msg
        deadline.check()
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
