"""Mission upload and setpoint streaming as real MAVLink bytes over loopback UDP.

A test autopilot thread (its own pymavlink connection on 127.0.0.1) sends HEARTBEATs and
runs the vehicle side of the mission protocol; the items it receives must be the waypoints
in the mission frame (eq. M1/M2 of micrl_planner.mavlink).
"""

from __future__ import annotations

import os
import socket
import threading
import time

import numpy as np
import pytest

from micrl_planner import mavlink as mv

WAYPOINTS = np.array([[3.5, 1.0, 1.0], [3.5, 3.2, 1.0], [5.9, 5.6, 1.0], [5.9, 10.45, 1.0]])


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


class Autopilot(threading.Thread):
    """Vehicle side of the mission protocol on a pymavlink connection (system 1/1).

    drop_counts: MISSION_COUNTs to ignore first (a lost packet, to exercise resends);
    use_int: request with MISSION_REQUEST_INT (else the legacy MISSION_REQUEST);
    ack: the MISSION_ACK type to answer with; silent: never send anything.
    """

    def __init__(self, url: str, drop_counts: int = 0, use_int: bool = True,
                 ack: int = mv.MAV_MISSION_ACCEPTED, silent: bool = False,
                 deadline_s: float = 20.0):
        super().__init__(daemon=True)
        os.environ.setdefault('MAVLINK20', '1')
        from pymavlink import mavutil

        mavutil.set_dialect('common')
        self.conn = mavutil.mavlink_connection(url, source_system=1, source_component=1)
        self.drop_counts, self.use_int, self.ack, self.silent = drop_counts, use_int, ack, silent
        self.deadline = time.monotonic() + deadline_s
        self.items: dict[int, object] = {}
        self.setpoints: list = []
        self.counts_seen = 0
        self.acked = False
        self.stop = threading.Event()

    def request(self, seq: int) -> None:
        send = (self.conn.mav.mission_request_int_send if self.use_int
                else self.conn.mav.mission_request_send)
        send(255, 190, seq, 0)

    def run(self) -> None:
        count, last_hb = None, 0.0
        while not self.stop.is_set() and time.monotonic() < self.deadline:
            now = time.monotonic()
            if not self.silent and now - last_hb > 0.2:
                self.conn.mav.heartbeat_send(2, 12, 0, 0, 4)  # quadrotor, PX4, active
                last_hb = now
            msg = self.conn.recv_match(blocking=True, timeout=0.05)
            if msg is None or self.silent:
                continue
            kind = msg.get_type()
            if kind == 'MISSION_COUNT':
                self.counts_seen += 1
                if self.counts_seen <= self.drop_counts:
                    continue
                count = msg.count
                self.items.clear()
                self.request(0)
            elif kind == 'MISSION_ITEM_INT' and count is not None:
                self.items[msg.seq] = msg
                if msg.seq + 1 < count:
                    self.request(msg.seq + 1)
                else:
                    self.conn.mav.mission_ack_send(255, 190, self.ack, 0)
                    self.acked = True
            elif kind == 'SET_POSITION_TARGET_LOCAL_NED':
                self.setpoints.append(msg)
        self.conn.close()


def run_with(autopilot: Autopilot, fn):
    autopilot.start()
    try:
        return fn()
    finally:
        autopilot.stop.set()
        autopilot.join(timeout=5)


def received_positions(autopilot: Autopilot) -> np.ndarray:
    msgs = [autopilot.items[k] for k in sorted(autopilot.items)]
    return np.array([mv.item_position(m.frame, m.x, m.y, m.z) for m in msgs])


def test_map_to_ned_is_the_documented_swap_and_flip():
    p = np.array([[1.0, 2.0, 3.0]])
    assert mv.map_to_ned(p).tolist() == [[2.0, 1.0, -3.0]]
    assert np.allclose(mv.ned_to_map(mv.map_to_ned(WAYPOINTS)), WAYPOINTS)


@pytest.mark.parametrize('frame', ['ned', 'enu'])
def test_upload_over_udp_items_equal_waypoints(frame):
    port = free_port()
    ap = Autopilot(f'udpin:127.0.0.1:{port}')
    cfg = mv.MavlinkConfig(url=f'udpout:127.0.0.1:{port}', frame=frame, heartbeat_timeout_s=5)
    res = run_with(ap, lambda: mv.upload_mission(cfg, WAYPOINTS))
    assert ap.acked and res.target_system == 1 and res.resends == 0
    msgs = [ap.items[k] for k in sorted(ap.items)]
    assert [m.seq for m in msgs] == list(range(len(WAYPOINTS)))
    assert all(m.command == mv.MAV_CMD_NAV_WAYPOINT for m in msgs)
    assert all(m.frame == mv.FRAMES[frame] for m in msgs)
    assert [m.current for m in msgs] == [1, 0, 0, 0]
    # The bytes carry the converted frame: NED north = map y, east = map x, down = -z.
    first = msgs[-1]
    expect = mv.to_frame(WAYPOINTS[-1:], frame)[0]
    assert (first.x, first.y) == (round(expect[0] * 1e4), round(expect[1] * 1e4))
    assert first.z == pytest.approx(expect[2])
    assert np.allclose(received_positions(ap), WAYPOINTS, atol=1e-4)


def test_upload_to_udpin_side_and_legacy_requests():
    """We listen (udpin), the autopilot sends to us and asks with MISSION_REQUEST."""
    port = free_port()
    cfg = mv.MavlinkConfig(url=f'udpin:127.0.0.1:{port}', heartbeat_timeout_s=5)
    result = {}

    def upload():
        result['r'] = mv.upload_mission(cfg, WAYPOINTS)

    th = threading.Thread(target=upload, daemon=True)
    th.start()
    time.sleep(0.2)  # let the uploader bind its port before the autopilot sends
    ap = Autopilot(f'udpout:127.0.0.1:{port}', use_int=False)
    run_with(ap, lambda: th.join(timeout=15))
    assert not th.is_alive() and 'r' in result
    assert np.allclose(received_positions(ap), WAYPOINTS, atol=1e-4)


def test_lost_count_is_resent():
    port = free_port()
    ap = Autopilot(f'udpin:127.0.0.1:{port}', drop_counts=2)
    cfg = mv.MavlinkConfig(url=f'udpout:127.0.0.1:{port}', item_timeout_s=0.3, retries=3)
    res = run_with(ap, lambda: mv.upload_mission(cfg, WAYPOINTS))
    assert res.resends == 2 and ap.counts_seen == 3
    assert np.allclose(received_positions(ap), WAYPOINTS, atol=1e-4)


def test_rejected_mission_is_a_clear_error():
    port = free_port()
    ap = Autopilot(f'udpin:127.0.0.1:{port}', ack=4)  # MAV_MISSION_NO_SPACE
    cfg = mv.MavlinkConfig(url=f'udpout:127.0.0.1:{port}')
    with pytest.raises(mv.MavlinkError, match='rejected the mission .MAV_MISSION_NO_SPACE'):
        run_with(ap, lambda: mv.upload_mission(cfg, WAYPOINTS))


def test_silent_peer_fails_within_the_deadline():
    port = free_port()
    ap = Autopilot(f'udpin:127.0.0.1:{port}', silent=True)
    cfg = mv.MavlinkConfig(url=f'udpout:127.0.0.1:{port}', heartbeat_timeout_s=0.8)
    t0 = time.monotonic()
    with pytest.raises(mv.MavlinkError) as err:
        run_with(ap, lambda: mv.upload_mission(cfg, WAYPOINTS))
    took = time.monotonic() - t0
    assert 0.8 <= took < 2.5
    assert str(err.value) == (f'udpout:127.0.0.1:{port}: no HEARTBEAT from an autopilot '
                              f'within 0.8 s')
    assert '\n' not in str(err.value)


def test_no_peer_at_all_fails_within_the_deadline():
    cfg = mv.MavlinkConfig(url=f'udpout:127.0.0.1:{free_port()}', heartbeat_timeout_s=0.5)
    t0 = time.monotonic()
    with pytest.raises(mv.MavlinkError, match='no HEARTBEAT'):
        mv.upload_mission(cfg, WAYPOINTS)
    assert time.monotonic() - t0 < 2.0


def test_stream_setpoints_arrive_in_ned():
    port = free_port()
    ap = Autopilot(f'udpin:127.0.0.1:{port}')
    cfg = mv.MavlinkConfig(url=f'udpout:127.0.0.1:{port}', setpoint_rate_hz=50.0)
    n = run_with(ap, lambda: (mv.stream_setpoints(cfg, WAYPOINTS), time.sleep(0.3))[0])
    assert n == len(WAYPOINTS)
    got = np.array([[m.x, m.y, m.z] for m in ap.setpoints])
    assert got.shape == WAYPOINTS.shape
    assert np.allclose(mv.ned_to_map(got), WAYPOINTS, atol=1e-5)
    assert all(m.type_mask == mv.POSITION_ONLY_MASK and m.coordinate_frame == 1
               for m in ap.setpoints)


@pytest.mark.parametrize('url', ['udpout:10.0.0.1:14550', 'udpin:0.0.0.0:14550',
                                 'tcp:127.0.0.1:5760', 'udpout:127.0.0.1:0', 'serial'])
def test_non_loopback_or_malformed_urls_are_refused(url):
    with pytest.raises(mv.MavlinkError) as err:
        mv.MavlinkConfig(url=url)
    assert '\n' not in str(err.value) and url in str(err.value)


def test_nan_waypoints_are_refused():
    with pytest.raises(mv.MavlinkError, match='finite'):
        mv.mission_items([[1.0, float('nan'), 1.0]])
