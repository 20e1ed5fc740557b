"""Missions to a MAVLink autopilot: waypoints as MISSION_ITEM_INTs in a global frame, the free
arena as an inclusion fence, and the mission protocol's upload and read back (GCS side).

- Mission items: MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, x = round(1e7 · lat), y = round(1e7 ·
  lon), z = height above the origin (m): the vehicle's home altitude is taken to be the
  arena floor. 1e-7° is ≤ 1.1 cm.
- Upload (mavlink.io "Mission Protocol"), for the FENCE and then the MISSION type:
  MISSION_COUNT → for each MISSION_REQUEST_INT or MISSION_REQUEST the item as
  MISSION_ITEM_INT → MISSION_ACK. NO_SPACE is waited out, ArduPilot's home item 0 is
  prepended, INVALID_SEQUENCE resumes with the item requested next; docs/design.md
  ("MAVLink missions") says why each rule is there.
- The fence is the free arena (drone_sim.arena.ARENA.free_bounds()) as one
  MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION polygon, counter-clockwise from the lower-left
  corner, param1 = the vertex count.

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
    MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL_INT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    MAV_MISSION_ACCEPTED,
    MAV_MISSION_INVALID_SEQUENCE,
    MAV_MISSION_NO_SPACE,
    MAV_MISSION_TYPE_FENCE,
    MAV_MISSION_TYPE_MISSION,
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


def mission_items(waypoints, origin: GeoOrigin = _ORIGIN, acceptance_radius: float = 0.1,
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


def fence_items(polygon=None, origin: GeoOrigin = _ORIGIN) -> list[MissionItem]:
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
