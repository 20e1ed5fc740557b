"""Global-frame missions, the arena fence and setpoints as real MAVLink bytes over loopback.

A test vehicle thread (its own pymavlink connection on 127.0.0.1: UDP, TCP or a pty as a
serial line) sends HEARTBEATs and runs the vehicle side of the mission protocol. In its
ArduPilot manner (what ArduCopter SITL does, shared/notes/ardupilot-sitl.md) it announces
MAV_AUTOPILOT_ARDUPILOTMEGA, answers MAV_MISSION_NO_SPACE while its storage is not ready,
requests items with MISSION_REQUEST (id 40), keeps its own home as item 0 and reads items
back in their non-INT frames. The geodesy is checked against pymap3d and by hand.
"""

from __future__ import annotations

import math
import os
import socket
import threading
import time

import numpy as np
import pytest

from drone_sim.arena import ARENA
from micrl_planner.vehicle import geo
from micrl_planner.vehicle import mavlink as mv
from micrl_planner.vehicle import mission as ms

WAYPOINTS = np.array([[3.5, 1.0, 1.0], [3.5, 3.2, 1.0], [5.9, 5.6, 1.0], [5.9, 10.45, 1.0]])
ORIGIN = geo.GeoOrigin()
#: To the INT frames' non-INT form, as ArduPilot reads items back.
NON_INT = {mv.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: mv.MAV_FRAME_GLOBAL_RELATIVE_ALT,
           mv.MAV_FRAME_GLOBAL_INT: mv.MAV_FRAME_GLOBAL}


def free_port(kind=socket.SOCK_DGRAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def _mavutil():
    os.environ.setdefault('MAVLINK20', '1')
    from pymavlink import mavutil

    mavutil.set_dialect('common')
    return mavutil


class Autopilot(threading.Thread):
    """Vehicle side of the mission protocol on a pymavlink connection (system 1/1).

    ardupilot: behave as ArduPilot (module docstring), else as PX4 (MISSION_REQUEST_INT,
    no home item, frames stored as sent); not_ready_s: answer NO_SPACE this long after the
    start; drop_counts: MISSION_COUNTs to ignore first (a lost packet); ack: the MISSION_ACK
    type that ends an upload; silent: never send anything; conn: a ready connection;
    hostile: 'rerequest' (every count and item answered by a request of item 0 again),
    'stale-acks' (every count answered by a stream of ACCEPTED acks, as of an earlier upload),
    'other-type' (every count answered by a stream of requests of the other mission type),
    'wrong-seq'
    (every read-back request answered with item 0), all without end; refuse_arm: arming
    requests answered MAV_RESULT_TEMPORARILY_REJECTED first; gps_origin: its EKF origin (lat,
    lon, alt AMSL), answered to MAV_CMD_REQUEST_MESSAGE 49 as GPS_GLOBAL_ORIGIN, None for none
    (then MAV_RESULT_FAILED); ``origin_sets``: the SET_GPS_GLOBAL_ORIGINs received, each
    becoming its origin; ``commands``: the other COMMAND_LONGs
    received, as (command, param1, param2), each answered ACCEPTED; ``mode``: the custom mode
    set last.
    """

    def __init__(self, url: str | None = None, ardupilot: bool = True,
                 not_ready_s: float = 0.0, drop_counts: int = 0,
                 ack: int = mv.MAV_MISSION_ACCEPTED, silent: bool = False,
                 deadline_s: float = 20.0, conn=None, use_int: bool | None = None,
                 restarts: int = 0, hostile: str = '', refuse_arm: int = 0,
                 gps_origin: tuple[float, float, float] | None = (ORIGIN.lat, ORIGIN.lon,
                                                                  ORIGIN.alt)):
        super().__init__(daemon=True)
        mavutil = _mavutil()
        self.conn = conn or mavutil.mavlink_connection(url, source_system=1,
                                                       source_component=1)
        self.ardupilot, self.not_ready_s = ardupilot, not_ready_s
        self.use_int = (not ardupilot) if use_int is None else use_int
        self.drop_counts, self.ack, self.silent = drop_counts, ack, silent
        self.restarts, self.hostile, self.refuse_arm = restarts, hostile, refuse_arm
        self.commands: list[tuple[int, float, float]] = []
        self.gps_origin, self.origin_sets = gps_origin, []
        self.mode = 0
        self.t0 = time.monotonic()
        self.deadline = self.t0 + deadline_s
        self.items: dict[int, object] = {}          # the last upload's messages, by seq
        self.stored: dict[int, list] = {0: [], 1: []}   # accepted items by mission type
        self.receiving: dict[int, tuple[int, dict]] = {}
        self.setpoints: list = []
        self.setpoint_times: list[float] = []
        self.counts_seen = 0
        self.no_space_sent = 0
        self.acked = False
        self.stop = threading.Event()
        self.home = ms.MissionItem(0, mv.MAV_FRAME_GLOBAL, mv.MAV_CMD_NAV_WAYPOINT, 0, 1,
                                   0.0, 0.0, 0.0, 0.0, round(ORIGIN.lat * 1e7),
                                   round(ORIGIN.lon * 1e7), ORIGIN.alt)

    def request(self, seq: int, mission_type: int) -> None:
        send = (self.conn.mav.mission_request_int_send if self.use_int
                else self.conn.mav.mission_request_send)
        send(255, 190, seq, mission_type)

    def readback(self, mission_type: int) -> list:
        items = list(self.stored[mission_type])
        if self.ardupilot:
            items = [dataclass_replace(it, frame=NON_INT.get(it.frame, it.frame))
                     for it in items]
            if mission_type == 0 and items:
                items[0] = self.home
        return items

    def on(self, msg) -> None:
        kind, mav = msg.get_type(), self.conn.mav
        mtype = getattr(msg, 'mission_type', 0)
        if self.hostile and self.on_hostile(kind, msg, mtype):
            return
        if kind == 'MISSION_COUNT':
            self.counts_seen += 1
            if self.counts_seen <= self.drop_counts:
                return
            if time.monotonic() - self.t0 < self.not_ready_s:
                mav.statustext_send(6, b'Only 0 items are supported')
                mav.mission_ack_send(255, 190, mv.MAV_MISSION_NO_SPACE, mtype)
                self.no_space_sent += 1
                return
            self.receiving[mtype] = (msg.count, {})
            self.items.clear()
            self.request(0, mtype)
        elif kind == 'MISSION_ITEM_INT' and mtype in self.receiving:
            count, got = self.receiving[mtype]
            if self.restarts and msg.seq == 1:
                # as ArduPilot when a resent MISSION_COUNT restarted the upload: NACK the item
                # that is not the one it now expects, keep the upload open, ask for item 0
                self.restarts -= 1
                got.clear()
                mav.mission_ack_send(255, 190, mv.MAV_MISSION_INVALID_SEQUENCE, mtype)
                self.request(0, mtype)
                return
            got[msg.seq] = msg
            self.items[msg.seq] = msg
            if msg.seq + 1 < count:
                self.request(msg.seq + 1, mtype)
                return
            mav.mission_ack_send(255, 190, self.ack, mtype)
            del self.receiving[mtype]
            if self.ack == mv.MAV_MISSION_ACCEPTED:
                self.stored[mtype] = [ms.MissionItem.of(got[k]) for k in sorted(got)]
                self.acked = True
        elif kind == 'MISSION_REQUEST_LIST':
            mav.mission_count_send(255, 190, len(self.readback(mtype)), mtype)
        elif kind == 'MISSION_REQUEST_INT':
            items = self.readback(mtype)
            if msg.seq < len(items):
                it = items[msg.seq]
                mav.mission_item_int_send(255, 190, msg.seq, it.frame, it.command, 0,
                                          it.autocontinue, it.param1, it.param2, it.param3,
                                          it.param4, it.x, it.y, it.z, mtype)
        elif kind == 'SET_POSITION_TARGET_LOCAL_NED':
            self.setpoints.append(msg)
            self.setpoint_times.append(time.monotonic())
        elif kind == 'COMMAND_LONG' and msg.command == 512:       # MAV_CMD_REQUEST_MESSAGE
            if int(msg.param1) == 49 and self.gps_origin is not None:
                lat, lon, alt = self.gps_origin
                mav.gps_global_origin_send(round(lat * 1e7), round(lon * 1e7), round(alt * 1e3))
                mav.command_ack_send(msg.command, mv.MAV_RESULT_ACCEPTED)
            else:
                mav.command_ack_send(msg.command, 4)                  # MAV_RESULT_FAILED
        elif kind == 'SET_GPS_GLOBAL_ORIGIN':
            self.origin_sets.append(msg)
            self.gps_origin = (msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)
        elif kind == 'COMMAND_LONG':
            result = mv.MAV_RESULT_ACCEPTED
            if msg.command == mv.MAV_CMD_COMPONENT_ARM_DISARM and self.refuse_arm > 0:
                self.refuse_arm -= 1
                result = 1                                  # MAV_RESULT_TEMPORARILY_REJECTED
            else:
                self.commands.append((msg.command, msg.param1, msg.param2))
                if msg.command == mv.MAV_CMD_DO_SET_MODE:
                    self.mode = int(msg.param2)
            mav.command_ack_send(msg.command, result)

    def on_hostile(self, kind: str, msg, mtype: int) -> bool:
        """The hostile answer to msg; True when it replaces the protocol's."""
        mav, other = self.conn.mav, 1 - mtype
        if self.hostile == 'rerequest' and kind in ('MISSION_COUNT', 'MISSION_ITEM_INT'):
            self.request(0, mtype)
        elif self.hostile == 'stale-acks' and kind in ('MISSION_COUNT', 'MISSION_ITEM_INT'):
            for _ in range(20):
                mav.mission_ack_send(255, 190, mv.MAV_MISSION_ACCEPTED, mtype)
                time.sleep(0.02)
        elif self.hostile == 'other-type' and kind in ('MISSION_COUNT', 'MISSION_ITEM_INT'):
            for _ in range(20):
                self.request(0, other)
                time.sleep(0.02)
        elif self.hostile == 'wrong-seq' and kind == 'MISSION_REQUEST_INT' and msg.seq > 0:
            it = self.home
            mav.mission_item_int_send(255, 190, 0, it.frame, it.command, 0, 1, 0, 0, 0, 0,
                                      it.x, it.y, it.z, mtype)
        else:
            return False
        self.counts_seen += kind == 'MISSION_COUNT'
        return True

    def run(self) -> None:
        last_hb = 0.0
        autopilot = mv.MAV_AUTOPILOT_ARDUPILOTMEGA if self.ardupilot else 12
        while not self.stop.is_set() and time.monotonic() < self.deadline:
            now = time.monotonic()
            if not self.silent and now - last_hb > 0.2:
                self.conn.mav.heartbeat_send(2, autopilot, 0, 0, 4)  # quadrotor, active
                last_hb = now
            msg = self.conn.recv_match(blocking=True, timeout=0.05)
            if msg is not None and not self.silent:
                self.on(msg)
        self.conn.close()


def dataclass_replace(item, **kw):
    import dataclasses

    return dataclasses.replace(item, **kw)


def run_with(autopilot: Autopilot, fn):
    autopilot.start()
    try:
        return fn()
    finally:
        autopilot.stop.set()
        autopilot.join(timeout=5)


def positions(items, origin=ORIGIN) -> np.ndarray:
    return ms.item_positions([ms.MissionItem.of(m) if not isinstance(m, ms.MissionItem) else m
                              for m in items], origin)


def received_positions(autopilot: Autopilot, origin=ORIGIN) -> np.ndarray:
    """The uploaded waypoints in map (home left out for an ArduPilot vehicle)."""
    msgs = [ms.MissionItem.of(autopilot.items[k]) for k in sorted(autopilot.items)]
    return positions(ms.waypoint_items(msgs), origin)


# ----------------------------------------------------------------------------- geodesy
@pytest.mark.parametrize('origin', [ORIGIN, geo.GeoOrigin(-33.8688, 151.2093, 12.0, 37.0),
                                    geo.GeoOrigin(64.1, -21.9, 0.0, -120.0)])
def test_enu_to_geodetic_agrees_with_pymap3d(origin):
    pymap3d = pytest.importorskip('pymap3d')
    rng = np.random.default_rng(0)
    enu = np.vstack([rng.uniform([-10, -10, -5], [10, 15, 5], size=(50, 3)),
                     rng.uniform([-5000, -5000, -100], [5000, 5000, 500], size=(50, 3))])
    lat, lon, alt = geo.enu_to_geodetic(enu, origin)
    rlat, rlon, ralt = pymap3d.enu2geodetic(enu[:, 0], enu[:, 1], enu[:, 2], origin.lat,
                                            origin.lon, origin.alt)
    assert np.abs(lat - rlat).max() < 1e-10 and np.abs(lon - rlon).max() < 1e-10
    assert np.abs(alt - ralt).max() < 1e-6
    back = geo.geodetic_to_enu(lat, lon, alt, origin)
    assert np.abs(back - enu).max() < 1e-6
    e, n, u = pymap3d.geodetic2enu(lat, lon, alt, origin.lat, origin.lon, origin.alt)
    assert np.abs(np.column_stack([e, n, u]) - enu).max() < 1e-6


def test_geodesy_by_hand_at_the_equator():
    """1 km north of (0°, 0°, 0 m) along the tangent plane: Δφ = atan(d / (a(1 − e²)))
    to first order, h = d² / (2 a (1 − e²)); 1 km east: Δλ = atan(d / a), h = d² / (2a)."""
    o = geo.GeoOrigin(0.0, 0.0, 0.0)
    a, e2 = 6378137.0, 0.00669437999014
    m = a * (1 - e2)                       # meridian radius of curvature at the equator
    lat, lon, h = geo.enu_to_geodetic([[0.0, 1000.0, 0.0], [1000.0, 0.0, 0.0]], o)
    assert lat[0] == pytest.approx(math.degrees(1000.0 / m), abs=1e-9)   # 0.0090437°
    assert lon[0] == pytest.approx(0.0, abs=1e-12)
    assert h[0] == pytest.approx(1000.0 ** 2 / (2 * m), abs=1e-3)       # 0.0789 m
    assert lat[1] == pytest.approx(0.0, abs=1e-12)
    assert lon[1] == pytest.approx(math.degrees(math.atan(1000.0 / a)), abs=1e-12)
    assert h[1] == pytest.approx(math.hypot(a, 1000.0) - a, abs=1e-6)   # 0.0784 m


def test_yaw_turns_the_map_and_ned_is_the_documented_swap():
    p = np.array([[1.0, 2.0, 3.0]])
    assert geo.map_to_ned(p).tolist() == [[2.0, 1.0, -3.0]]
    assert np.allclose(geo.map_to_enu([[1.0, 0.0, 0.0]], 90.0), [[0.0, 1.0, 0.0]])  # x north
    assert np.allclose(geo.map_to_ned([[1.0, 0.0, 2.0]], 90.0), [[1.0, 0.0, -2.0]])
    for yaw in (0.0, 33.0):
        assert np.allclose(geo.ned_to_map(geo.map_to_ned(WAYPOINTS, yaw), yaw), WAYPOINTS)
    lat, lon, rel = geo.map_to_global([[0.0, 0.0, 1.0]], ORIGIN)
    assert (lat[0], lon[0]) == pytest.approx((ORIGIN.lat, ORIGIN.lon), abs=1e-12)
    assert rel[0] == pytest.approx(1.0, abs=1e-6)


def test_items_convert_back_to_the_plan_within_2_cm():
    for origin in (ORIGIN, geo.GeoOrigin(51.0, -0.1, 30.0, 72.0)):
        items = ms.mission_items(WAYPOINTS, origin, home=True)
        assert items[0].frame == mv.MAV_FRAME_GLOBAL_INT and items[0].z == origin.alt
        assert all(it.frame == mv.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT for it in items[1:])
        assert [it.seq for it in items] == list(range(len(WAYPOINTS) + 1))
        assert np.abs(ms.item_positions(items[1:], origin) - WAYPOINTS).max() < 0.02


def test_fence_is_the_free_arena():
    x0, x1, y0, y1 = ARENA.free_bounds()
    assert ms.fence_polygon().tolist() == [[x0, y0], [x1, y0], [x1, y1], [x0, y1]]
    items = ms.fence_items(origin=ORIGIN)
    assert all(it.command == mv.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
               and it.param1 == 4 and it.mission_type == mv.MAV_MISSION_TYPE_FENCE
               for it in items)
    assert np.abs(ms.item_positions(items)[:, :2] - ms.fence_polygon()).max() < 0.02


# ----------------------------------------------------------------------------- ArduPilot
#: What a default mission holds after home: take-off, speed, the waypoints, land.
MISSION_COMMANDS = [mv.MAV_CMD_NAV_TAKEOFF, mv.MAV_CMD_DO_CHANGE_SPEED,
                    *[mv.MAV_CMD_NAV_WAYPOINT] * len(WAYPOINTS), mv.MAV_CMD_NAV_LAND]


def check_upload(ap: Autopilot, res: ms.UploadResult, fenced: bool = True) -> None:
    """What the vehicle stored is the default mission of the plan (take-off, 1 m/s, the
    waypoints within 0.05 m, land at the last) and the free arena fence, enabled."""
    assert ap.acked and res.target_system == 1
    mission = ap.stored[mv.MAV_MISSION_TYPE_MISSION]
    if ap.ardupilot:
        assert res.home_first and mission[0].frame == mv.MAV_FRAME_GLOBAL_INT
        mission = mission[1:]
    assert [it.command for it in mission] == MISSION_COMMANDS
    takeoff, speed, land = mission[0], mission[1], mission[-1]
    assert np.abs(positions([takeoff]) - WAYPOINTS[:1]).max() < 0.05
    assert (speed.param1, speed.param2) == (1.0, 1.0)
    assert np.abs(positions([land])[0, :2] - WAYPOINTS[-1, :2]).max() < 0.05 and land.z == 0
    assert np.abs(positions(ms.waypoint_items(mission)) - WAYPOINTS).max() < 0.05
    fence = ap.stored[mv.MAV_MISSION_TYPE_FENCE]
    if fenced:
        assert [it.command for it in fence][:4] == \
            [mv.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION] * 4
        assert np.abs(positions(fence[:4])[:, :2] - ms.fence_polygon()).max() < 0.05
        assert (mv.MAV_CMD_DO_FENCE_ENABLE, 1.0, 0.0) in ap.commands


def test_ardupilot_over_udp_no_space_then_legacy_requests_then_read_back():
    port = free_port()
    ap = Autopilot(f'udpin:127.0.0.1:{port}', not_ready_s=1.0)
    cfg = mv.MavlinkConfig(url=f'udpout:127.0.0.1:{port}', storage_retry_s=0.2)

    def upload_and_read():
        res = ms.upload_mission(cfg, WAYPOINTS)
        return res, ms.download(cfg), ms.download(cfg, mv.MAV_MISSION_TYPE_FENCE)

    res, mission, fence = run_with(ap, upload_and_read)
    check_upload(ap, res)
    assert res.no_space >= 2 and ap.no_space_sent == res.no_space and not ap.use_int
    # read back as ArduPilot does: home (frame GLOBAL) first, then frame 3, fence frame 0
    assert mission[0].frame == mv.MAV_FRAME_GLOBAL
    wps = ms.waypoint_items(mission)
    assert all(it.frame == mv.MAV_FRAME_GLOBAL_RELATIVE_ALT for it in wps)
    assert np.abs(ms.item_positions(wps) - WAYPOINTS).max() < 0.05
    assert np.abs(ms.item_positions(mission[:1]) - [0.0, 0.0, 0.0]).max() < 0.05
    assert all(it.frame == mv.MAV_FRAME_GLOBAL for it in fence)
    assert np.abs(ms.item_positions(fence)[:, :2] - ms.fence_polygon()).max() < 0.05


def test_ardupilot_over_tcp():
    """The vehicle listens on TCP as SITL does on 5760; we connect (tcp:)."""
    port = free_port(socket.SOCK_STREAM)
    ap = Autopilot(f'tcpin:127.0.0.1:{port}', not_ready_s=0.5)
    cfg = mv.MavlinkConfig(url=f'tcp:127.0.0.1:{port}', storage_retry_s=0.2)
    ap.start()
    try:
        time.sleep(0.1)      # tcpin binds in the constructor; give its loop a moment
        res = ms.upload_mission(cfg, WAYPOINTS)
    finally:
        ap.stop.set()
        ap.join(timeout=5)
    check_upload(ap, res)
    assert res.no_space >= 1


def test_ardupilot_over_a_serial_line():
    """A pty pair as the serial line: the vehicle on the master, we on the slave device."""
    pytest.importorskip('serial')
    mavutil = _mavutil()
    master, slave = os.openpty()
    os.set_blocking(master, False)

    class PtyLink(mavutil.mavfile):
        def __init__(self, fd):
            mavutil.mavfile.__init__(self, fd, 'pty', source_system=1, source_component=1)

        def recv(self, n=None):
            try:
                return os.read(self.fd, n or self.mav.bytes_needed())
            except (BlockingIOError, OSError):
                return b''

        def write(self, buf):
            os.write(self.fd, buf)

        def close(self):
            pass

    ap = Autopilot(conn=PtyLink(master))
    cfg = mv.MavlinkConfig(url=f'{os.ttyname(slave)},115200')
    try:
        res = run_with(ap, lambda: ms.upload_mission(cfg, WAYPOINTS))
    finally:
        os.close(slave)
        os.close(master)
    check_upload(ap, res)


def test_px4_manner_requests_int_and_gets_no_home_item():
    port = free_port()
    ap = Autopilot(f'udpin:127.0.0.1:{port}', ardupilot=False)
    cfg = mv.MavlinkConfig(url=f'udpout:127.0.0.1:{port}')
    res = run_with(ap, lambda: ms.upload_mission(cfg, WAYPOINTS))
    check_upload(ap, res)
    assert not res.home_first and len(res.items) == len(MISSION_COMMANDS) and res.no_space == 0
    assert [it.current for it in res.items] == [1] + [0] * (len(MISSION_COMMANDS) - 1)


def test_no_fence_uploads_the_mission_only():
    port = free_port()
    ap = Autopilot(f'udpin:127.0.0.1:{port}')
    cfg = mv.MavlinkConfig(url=f'udpout:127.0.0.1:{port}', fence=False)
    res = run_with(ap, lambda: ms.upload_mission(cfg, WAYPOINTS))
    assert res.fence == () and ap.stored[mv.MAV_MISSION_TYPE_FENCE] == []
    assert np.abs(received_positions(ap) - WAYPOINTS).max() < 0.05


@pytest.mark.parametrize('end, last', [('rtl', mv.MAV_CMD_NAV_RETURN_TO_LAUNCH),
                                       ('loiter', mv.MAV_CMD_NAV_LOITER_UNLIM),
                                       ('none', mv.MAV_CMD_NAV_WAYPOINT)])
def test_the_mission_s_end_action_and_take_off_are_chosen(end, last):
    items = ms.mission_items(WAYPOINTS, ORIGIN, home=True, takeoff=False, end=end)
    assert [it.command for it in items[1:-1]] == [mv.MAV_CMD_NAV_WAYPOINT] * (
        len(WAYPOINTS) - (end == 'none'))
    assert items[-1].command == last and [it.seq for it in items] == list(range(len(items)))
    if end == 'loiter':
        assert np.abs(positions(items[-1:]) - WAYPOINTS[-1:]).max() < 0.05
    with pytest.raises(mv.MavlinkError, match='mission_end must be one of land, rtl'):
        mv.MavlinkConfig(url='udpout:127.0.0.1:1', mission_end='crash')


def test_the_known_obstacle_is_an_exclusion_zone():
    from drone_sim.arena import Layout

    layout = Layout(goal=(2.0, 10.5), obstacle=(3.2, 4.3))
    port = free_port()
    ap = Autopilot(f'udpin:127.0.0.1:{port}')
    cfg = mv.MavlinkConfig(url=f'udpout:127.0.0.1:{port}')
    res = run_with(ap, lambda: ms.upload_mission(cfg, WAYPOINTS, layout))
    check_upload(ap, res)
    fence = ap.stored[mv.MAV_MISSION_TYPE_FENCE]
    assert [it.command for it in fence[4:]] == [mv.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION] * 4
    assert all(it.param1 == 4 for it in fence)
    x0, x1, y0, y1 = layout.obstacle_box()
    h = ARENA.half_hull
    want = [[x0 - h, y0 - h], [x1 + h, y0 - h], [x1 + h, y1 + h], [x0 - h, y1 + h]]
    assert np.abs(positions(fence[4:])[:, :2] - want).max() < 0.02


@pytest.mark.parametrize('ardupilot', [True, False])
def test_start_arms_and_flies_the_mission(ardupilot):
    """ArduPilot: GUIDED, arm (asked again while refused), AUTO, MISSION_START; PX4: arm,
    MISSION_START."""
    port = free_port()
    ap = Autopilot(f'udpin:127.0.0.1:{port}', ardupilot=ardupilot, refuse_arm=2)
    cfg = mv.MavlinkConfig(url=f'udpout:127.0.0.1:{port}', start=True, item_timeout_s=0.3)
    res = run_with(ap, lambda: ms.upload_mission(cfg, WAYPOINTS))
    check_upload(ap, res)
    arm, start = (mv.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0), (mv.MAV_CMD_MISSION_START, 0, 0)
    mode = mv.MAV_CMD_DO_SET_MODE
    flown = [c for c in ap.commands if c[0] != mv.MAV_CMD_DO_FENCE_ENABLE]
    if ardupilot:
        assert flown == [(mode, 1.0, 4.0), arm, (mode, 1.0, 3.0), start] and ap.mode == 3
    else:
        assert flown == [arm, start]
    assert ap.refuse_arm == 0


def test_a_vehicle_that_never_arms_is_one_line_within_the_deadline():
    port = free_port()
    ap = Autopilot(f'udpin:127.0.0.1:{port}', refuse_arm=10**6)
    cfg = mv.MavlinkConfig(url=f'udpout:127.0.0.1:{port}', start=True, item_timeout_s=0.2,
                           arm_timeout_s=1.0)
    t0 = time.monotonic()
    with pytest.raises(mv.MavlinkError, match=r'would not arm within 1 s \(MAV_RESULT_TEMP'):
        run_with(ap, lambda: ms.upload_mission(cfg, WAYPOINTS))
    assert time.monotonic() - t0 < 4.0


def test_udpin_side_receives_the_autopilot():
    """We listen (udpin), the autopilot sends to us."""
    port = free_port()
    cfg = mv.MavlinkConfig(url=f'udpin:127.0.0.1:{port}', heartbeat_timeout_s=5)
    result = {}

    def upload():
        result['r'] = ms.upload_mission(cfg, WAYPOINTS)

    th = threading.Thread(target=upload, daemon=True)
    th.start()
    time.sleep(0.2)  # let the uploader bind its port before the autopilot sends
    ap = Autopilot(f'udpout:127.0.0.1:{port}')
    run_with(ap, lambda: th.join(timeout=15))
    assert not th.is_alive() and 'r' in result
    check_upload(ap, result['r'])


def test_lost_count_is_resent():
    port = free_port()
    ap = Autopilot(f'udpin:127.0.0.1:{port}', drop_counts=2)
    cfg = mv.MavlinkConfig(url=f'udpout:127.0.0.1:{port}', item_timeout_s=0.3, retries=3)
    res = run_with(ap, lambda: ms.upload_mission(cfg, WAYPOINTS))
    assert res.resends == 2 and ap.counts_seen == 4   # 3 fence counts, 1 mission count
    check_upload(ap, res)


def test_an_item_out_of_sequence_is_not_the_end_of_the_upload():
    port = free_port()
    ap = Autopilot(f'udpin:127.0.0.1:{port}', restarts=2)
    cfg = mv.MavlinkConfig(url=f'udpout:127.0.0.1:{port}')
    res = run_with(ap, lambda: ms.upload_mission(cfg, WAYPOINTS))
    assert ap.restarts == 0
    check_upload(ap, res)


def test_storage_never_ready_is_one_clear_line_after_the_bounded_wait():
    port = free_port()
    ap = Autopilot(f'udpin:127.0.0.1:{port}', not_ready_s=60.0)
    cfg = mv.MavlinkConfig(url=f'udpout:127.0.0.1:{port}', storage_wait_s=1.0,
                           storage_retry_s=0.25)
    t0 = time.monotonic()
    with pytest.raises(mv.MavlinkError) as err:
        run_with(ap, lambda: ms.upload_mission(cfg, WAYPOINTS))
    assert time.monotonic() - t0 < 4.0
    text = str(err.value)
    assert '\n' not in text and 'MAV_MISSION_NO_SPACE for' in text and 'fence' in text
    assert "'Only 0 items are supported'" in text


def test_rejected_mission_is_a_clear_error():
    port = free_port()
    ap = Autopilot(f'udpin:127.0.0.1:{port}', ack=2)  # MAV_MISSION_UNSUPPORTED_FRAME
    cfg = mv.MavlinkConfig(url=f'udpout:127.0.0.1:{port}', fence=False)
    with pytest.raises(mv.MavlinkError,
                       match=r'rejected the mission \(MAV_MISSION_UNSUPPORTED_FRAME\)'):
        run_with(ap, lambda: ms.upload_mission(cfg, WAYPOINTS))


def test_silent_peer_fails_within_the_deadline():
    port = free_port()
    ap = Autopilot(f'udpin:127.0.0.1:{port}', silent=True)
    cfg = mv.MavlinkConfig(url=f'udpout:127.0.0.1:{port}', heartbeat_timeout_s=0.8)
    t0 = time.monotonic()
    with pytest.raises(mv.MavlinkError) as err:
        run_with(ap, lambda: ms.upload_mission(cfg, WAYPOINTS))
    took = time.monotonic() - t0
    assert 0.8 <= took < 2.5
    assert str(err.value) == (f'udpout:127.0.0.1:{port}: no HEARTBEAT from an autopilot '
                              f'within 0.8 s')


@pytest.mark.parametrize('hostile', ['rerequest', 'stale-acks', 'other-type'])
def test_a_talkative_peer_cannot_extend_the_upload_past_its_deadline(hostile):
    port = free_port()
    ap = Autopilot(f'udpin:127.0.0.1:{port}', hostile=hostile)
    cfg = mv.MavlinkConfig(url=f'udpout:127.0.0.1:{port}', item_timeout_s=0.2,
                           exchange_timeout_s=1.5)
    t0 = time.monotonic()
    with pytest.raises(mv.MavlinkError) as err:
        run_with(ap, lambda: ms.upload_mission(cfg, WAYPOINTS))
    assert 1.5 <= time.monotonic() - t0 < 3.0
    text = str(err.value)
    assert '\n' not in text and 'fence upload not finished within the 1.5 s deadline' in text
    assert ap.counts_seen >= 1


def test_a_peer_sending_the_wrong_items_cannot_extend_the_download():
    port = free_port()
    ap = Autopilot(f'udpin:127.0.0.1:{port}', hostile='wrong-seq')
    ap.stored[0] = ms.mission_items(WAYPOINTS, ORIGIN)
    cfg = mv.MavlinkConfig(url=f'udpout:127.0.0.1:{port}', item_timeout_s=0.2,
                           exchange_timeout_s=1.5)
    t0 = time.monotonic()
    with pytest.raises(mv.MavlinkError, match='mission download not finished within the 1.5 s'):
        run_with(ap, lambda: ms.download(cfg))
    assert time.monotonic() - t0 < 3.0


@pytest.mark.parametrize('url, words', [
    ('udpout:127.0.0.1:{udp}', 'no HEARTBEAT'),
    ('tcp:127.0.0.1:{tcp}', 'cannot open the link'),
    ('/dev/no-such-serial-device,57600', 'cannot open the link'),
])
def test_no_peer_at_all_is_one_line_within_the_deadline(url, words):
    if url.startswith('/dev'):
        pytest.importorskip('serial')
    url = url.format(udp=free_port(), tcp=free_port(socket.SOCK_STREAM))
    cfg = mv.MavlinkConfig(url=url, heartbeat_timeout_s=0.5)
    t0 = time.monotonic()
    with pytest.raises(mv.MavlinkError) as err:
        ms.upload_mission(cfg, WAYPOINTS)
    assert time.monotonic() - t0 < 2.0
    assert words in str(err.value) and url in str(err.value) and '\n' not in str(err.value)


def test_stream_setpoints_arrive_in_ned():
    port = free_port()
    ap = Autopilot(f'udpin:127.0.0.1:{port}')
    yaw = 30.0
    cfg = mv.MavlinkConfig(url=f'udpout:127.0.0.1:{port}', setpoint_rate_hz=50.0,
                           origin=geo.GeoOrigin(yaw=yaw))
    n = run_with(ap, lambda: (mv.stream_setpoints(cfg, WAYPOINTS), time.sleep(0.3))[0])
    assert n == len(WAYPOINTS)
    got = np.array([[m.x, m.y, m.z] for m in ap.setpoints])
    assert got.shape == WAYPOINTS.shape
    assert np.allclose(geo.ned_to_map(got, yaw), WAYPOINTS, atol=1e-5)
    assert all(m.type_mask == mv.POSITION_ONLY_MASK and m.coordinate_frame == 1
               for m in ap.setpoints)


@pytest.mark.parametrize('url, scheme', [
    ('udpin:0.0.0.0:14550', 'udpin'), ('udpout:192.168.1.2:14555', 'udpout'),
    ('tcp:127.0.0.1:5760', 'tcp'), ('tcpin:0.0.0.0:5760', 'tcpin'),
    ('/dev/ttyACM0,57600', 'serial'), ('/dev/ttyUSB0', 'serial')])
def test_link_urls(url, scheme):
    assert mv.parse_url(url).scheme == scheme
    assert mv.parse_url('/dev/ttyACM0,57600').baud == 57600


@pytest.mark.parametrize('url', ['udpout:127.0.0.1:0', 'udp:127.0.0.1', 'tcp::5760', 'serial',
                                 '/dev/ttyUSB0,fast', ''])
def test_malformed_urls_are_refused(url):
    with pytest.raises(mv.MavlinkError) as err:
        mv.MavlinkConfig(url=url)
    assert '\n' not in str(err.value) and url in str(err.value)


def test_bad_origin_and_nan_waypoints_are_refused():
    with pytest.raises(geo.GeoError, match='lat must lie'):
        geo.GeoOrigin(lat=95.0)
    with pytest.raises(geo.GeoError, match='finite'):
        geo.GeoOrigin(alt=float('nan'))
    with pytest.raises(mv.MavlinkError, match='finite'):
        ms.mission_items([[1.0, float('nan'), 1.0]])
