"""`adapt` against a real autopilot: ArduPilot's ArduCopter SITL, built from source.

Build one with ``tools/build-sitl.sh`` (shared/notes/ardupilot-sitl.md); the binary is
``$MICRL_SITL`` or ``/work/sitl/ardupilot/build/sitl/bin/arducopter``, its default
parameters ``Tools/autotest/default_params/copter.parm`` of the same source tree (or
``$MICRL_SITL_DEFAULTS``). Without one every test here is skipped with one message. Marked
``expensive``: ``make test`` skips them, ``make test-sitl`` (``pytest -q tests/test_sitl.py``)
runs them.

SITL runs at ``--speedup`` ``$MICRL_SITL_SPEEDUP`` (default 10: its EKF needs ~76 s of
simulated time before it can arm) with its home at the default GeoOrigin (the arena's
lower-left corner), MAVLink on TCP 127.0.0.1:5760+10·I (SERIAL0, `adapt`'s link) and
5762+10·I (SERIAL1, the test's own monitor). Checked, with the figures printed:

1. a global-frame mission and the free-arena fence, uploaded at once after SITL's first
   HEARTBEAT (it answers NO_SPACE until its storage is ready), accepted and read back equal;
2. `adapt --once --mavlink tcp:…` (the installed executable, a real expert bag): the
   published plan, read back from SITL, within 0.05 m; the fence equal to the free arena;
3. GUIDED, armed (its own arming checks), taken off to the arena altitude, at speedup 1:
   the plan's 0.1 m path streamed as SET_POSITION_TARGET_LOCAL_NED at 10 Hz (1 m/s) is
   followed (LOCAL_POSITION_NED): steady lag, cross-track and altitude error bounded.
"""

from __future__ import annotations

import math
import os
import pathlib
import socket
import subprocess
import threading
import time

import numpy as np
import pytest
from conftest import executable
from test_adapt_ros import Listener, Proc, path_points

from demo_recorder.bag import write_episode_bag
from drone_sim.arena import ARENA, Layout
from drone_sim.env import DroneEnv
from drone_sim.expert import demonstrate
from drone_sim.sim_config import SimConfig
from micrl_planner.vehicle import geo
from micrl_planner.vehicle import mavlink as mv
from micrl_planner.vehicle import mission as ms

pytestmark = [pytest.mark.expensive, pytest.mark.ros]

DEFAULT_SITL = pathlib.Path('/work/sitl/ardupilot/build/sitl/bin/arducopter')
SITL = pathlib.Path(os.environ.get('MICRL_SITL', DEFAULT_SITL))
SPEEDUP = int(os.environ.get('MICRL_SITL_SPEEDUP', '10'))
ORIGIN = geo.GeoOrigin()
LAYOUT = Layout(goal=(2.0, 10.5), obstacle=(3.2, 4.3))
START = (1.5, 2.0)
DEADLINE = 120.0
FIGURES: dict[str, str] = {}
STARTED: list[float] = []   # time.monotonic() when SITL was started


def defaults_file() -> pathlib.Path:
    env = os.environ.get('MICRL_SITL_DEFAULTS')
    if env:
        return pathlib.Path(env)
    # SRC/build/sitl/bin/arducopter -> SRC/Tools/autotest/default_params/copter.parm
    return SITL.resolve().parents[3] / 'Tools/autotest/default_params/copter.parm'


def port_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind(('127.0.0.1', port))
        except OSError:
            return False
    return True


def wait_port(port: int, proc: subprocess.Popen, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            pytest.fail(f'SITL exited with {proc.returncode} before opening port {port}')
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            if s.connect_ex(('127.0.0.1', port)) == 0:
                return
        time.sleep(0.2)
    pytest.fail(f'SITL did not open TCP port {port} within {timeout} s')


@pytest.fixture(scope='module')
def sitl(tmp_path_factory):
    """A running ArduCopter SITL, home at the arena corner: yields (serial0, serial1 port)."""
    yield from run_sitl(tmp_path_factory, (ORIGIN.lat, ORIGIN.lon))


@pytest.fixture(scope='module')
def sitl_in_arena(tmp_path_factory):
    """A running ArduCopter SITL whose home (where it arms) is START, inside the free arena
    and its fence: yields (serial0 port, serial1 port)."""
    lat, lon, _ = geo.map_to_global([[*START, 0.0]], ORIGIN)
    yield from run_sitl(tmp_path_factory, (float(lat[0]), float(lon[0])))


def run_sitl(tmp_path_factory, home):
    """Start SITL with its home at (lat, lon) and the arena floor's altitude; yield its two
    ports; stop it."""
    if not SITL.is_file() or not os.access(SITL, os.X_OK):
        pytest.skip(f'no ArduCopter SITL binary at {SITL} (set MICRL_SITL, or build one with '
                    f'tools/build-sitl.sh)')
    parm = defaults_file()
    if not parm.is_file():
        pytest.skip(f'no SITL default parameters at {parm} (set MICRL_SITL_DEFAULTS)')
    instance = next(i for i in range(1, 40)
                    if port_free(5760 + 10 * i) and port_free(5762 + 10 * i))
    p0, p1 = 5760 + 10 * instance, 5762 + 10 * instance
    work = tmp_path_factory.mktemp('sitl')
    log = open(work / 'sitl.log', 'w')
    STARTED.append(time.monotonic())
    proc = subprocess.Popen(
        [str(SITL), '--model', '+', '--speedup', str(SPEEDUP), '--wipe', '--defaults',
         str(parm), '--home', f'{home[0]:.9f},{home[1]:.9f},{ORIGIN.alt},0',
         '-I', str(instance)], cwd=work, stdout=log, stderr=subprocess.STDOUT)
    try:
        wait_port(p0, proc, 30.0)
        mv.probe(cfg(p0))   # SITL starts once its first MAVLink client (SERIAL0) is there
        yield p0, p1
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)
        log.close()
        print('\nSITL figures:\n' + '\n'.join(f'  {k}: {v}' for k, v in FIGURES.items()))


@pytest.fixture(scope='module')
def bag(tmp_path_factory) -> pathlib.Path:
    with DroneEnv(SimConfig()) as env:
        ep = demonstrate(env, LAYOUT, seed=11)
    return write_episode_bag(tmp_path_factory.mktemp('sitl-bag') / 'demo', ep)


def cfg(port: int, **kw) -> mv.MavlinkConfig:
    return mv.MavlinkConfig(url=f'tcp:127.0.0.1:{port}', origin=ORIGIN,
                            heartbeat_timeout_s=30.0, **kw)


def read_back(port: int):
    return (ms.download(cfg(port)), ms.download(cfg(port), mv.MAV_MISSION_TYPE_FENCE))


def check_read_back(port: int, waypoints: np.ndarray, what: str, layout=None) -> None:
    mission, fence = read_back(port)
    # item 0 is SITL's home as its AHRS has it (0, 0 until its GPS fix), whatever was sent
    assert mission[0].frame == mv.MAV_FRAME_GLOBAL and len(mission) == len(waypoints) + 4
    FIGURES[f'{what} home read back'] = f'{mission[0].x / 1e7:.7f}, {mission[0].y / 1e7:.7f}'
    assert [it.command for it in mission[1:3]] == [mv.MAV_CMD_NAV_TAKEOFF,
                                                   mv.MAV_CMD_DO_CHANGE_SPEED]
    assert mission[-1].command == mv.MAV_CMD_NAV_LAND
    wps = ms.waypoint_items(mission)
    assert all(it.frame == mv.MAV_FRAME_GLOBAL_RELATIVE_ALT for it in wps)
    got = ms.item_positions(wps, ORIGIN)
    assert got.shape == waypoints.shape
    err = float(np.abs(got - waypoints).max())
    assert err < 0.05
    polygons = [ms.fence_polygon()] + ([ms.obstacle_polygon(layout)] if layout else [])
    assert [it.command for it in fence] == [mv.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION] * 4 \
        + [mv.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION] * 4 * (layout is not None)
    ferr = float(np.abs(ms.item_positions(fence, ORIGIN)[:, :2]
                        - np.concatenate(polygons)).max())
    assert ferr < 0.05
    FIGURES[f'{what} read-back error'] = (f'mission {err * 100:.2f} cm over {len(got)} '
                                          f'waypoints, fence {ferr * 100:.2f} cm')


def disable_fence(monitor_port: int) -> None:
    """The uploads enable the fence; the GUIDED tests take off at home, the arena corner,
    outside it."""
    mon = Monitor(monitor_port)
    try:
        assert mon.command(207, 0) == 0                # MAV_CMD_DO_FENCE_ENABLE 0
    finally:
        mon.close()


def test_mission_and_fence_accepted_at_once_after_boot(sitl):
    port, monitor_port = sitl
    wps = np.array([[3.5, 1.0, 1.0], [3.5, 5.0, 1.0], [1.5, 10.5, 1.0]])
    t0 = time.monotonic()
    res = ms.upload_mission(cfg(port, storage_wait_s=30.0), wps)
    FIGURES['first upload after boot'] = (
        f'{time.monotonic() - t0:.2f} s in all, {res.no_space} NO_SPACE answers waited out, '
        f'fence {res.fence_s:.2f} s, mission {res.mission_s:.2f} s (speedup {SPEEDUP})')
    assert res.home_first and res.autopilot == mv.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert len(res.items) == len(wps) + 4 and len(res.fence) == 4
    check_read_back(port, wps, 'direct upload')
    disable_fence(monitor_port)


def adapt_proc(bag, port: int, *params: str) -> Proc:
    """The installed `adapt --once` from START to SITL at ``port``, with ROS ``params``."""
    return Proc([executable('micrl_planner', 'adapt'), bag, '--once', '--start',
                 f'{START[0]},{START[1]}', '--mavlink', f'tcp:127.0.0.1:{port}', '--ros-args',
                 '-p', 'linger_s:=3.0', '-p', 'mavlink_timeout_s:=30.0',
                 *(a for p in params for a in ('-p', p))])


def test_adapt_mission_mode_is_accepted_and_reads_back_equal(sitl, bag):
    port, monitor_port = sitl
    listener = Listener()
    adapt = None
    try:
        t0 = time.monotonic()
        adapt = adapt_proc(bag, port, 'mavlink_mode:=mission')
        listener.spin_until(lambda: listener.paths, DEADLINE, '/planner/path', [adapt])
        pts = path_points(listener.paths[0])
        assert adapt.p.wait(timeout=DEADLINE) == 0, adapt.output
        line = next(ln for ln in adapt.output.splitlines() if 'accepted by system 1' in ln)
        FIGURES['adapt --mavlink-mode mission'] = (
            f'exit 0 in {time.monotonic() - t0:.1f} s; ' + line.split('tcp:')[-1])
        assert 'fence of 8 vertices with the obstacle excluded' in line and 'enabled' in line
        assert '(home first)' in line
    finally:
        listener.close()
        if adapt is not None:
            adapt.kill()
    check_read_back(port, pts, 'adapt mission', LAYOUT)
    disable_fence(monitor_port)


class Monitor:
    """The test's own MAVLink link to SITL (SERIAL1): commands, parameters, positions."""

    def __init__(self, port: int):
        os.environ.setdefault('MAVLINK20', '1')
        from pymavlink import mavutil

        mavutil.set_dialect('common')
        self.mavutil = mavutil
        self.conn = mavutil.mavlink_connection(f'tcp:127.0.0.1:{port}', source_system=254,
                                               source_component=190, retries=0)
        self.ned: list[tuple[float, np.ndarray]] = []   # (monotonic, NED position)
        self.acks: dict[int, int] = {}
        self.texts: list[str] = []
        self.stop = threading.Event()
        self.lock = threading.Lock()
        hb = self.conn.wait_heartbeat(timeout=30)
        assert hb is not None, 'no HEARTBEAT from SITL on SERIAL1'
        self.ts, self.tc = hb.get_srcSystem(), hb.get_srcComponent()
        self.thread = threading.Thread(target=self._read, daemon=True)
        self.thread.start()

    def _read(self):
        last_hb = 0.0
        while not self.stop.is_set():
            if time.monotonic() - last_hb > 0.5:
                with self.lock:
                    self.conn.mav.heartbeat_send(6, 8, 0, 0, 4)
                last_hb = time.monotonic()
            msg = self.conn.recv_match(blocking=True, timeout=0.05)
            if msg is None:
                continue
            kind = msg.get_type()
            if kind == 'LOCAL_POSITION_NED':
                self.ned.append((time.monotonic(), np.array([msg.x, msg.y, msg.z])))
            elif kind == 'COMMAND_ACK':
                self.acks[msg.command] = msg.result
            elif kind == 'STATUSTEXT':
                self.texts.append(str(msg.text))

    def command(self, cmd: int, *params, timeout: float = 5.0) -> int | None:
        self.acks.pop(cmd, None)
        p = [*params, 0, 0, 0, 0, 0, 0, 0][:7]
        with self.lock:
            self.conn.mav.command_long_send(self.ts, self.tc, cmd, 0, *p)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and cmd not in self.acks:
            time.sleep(0.05)
        return self.acks.get(cmd)

    def param(self, name: str, value: float) -> None:
        with self.lock:
            self.conn.mav.param_set_send(self.ts, self.tc, name.encode(), float(value), 9)

    def position(self) -> np.ndarray | None:
        return self.ned[-1][1] if self.ned else None

    def wait_near(self, ned, tol: float, timeout: float, what: str) -> float:
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout:
            p = self.position()
            if p is not None and np.linalg.norm(p - ned) < tol:
                return time.monotonic() - t0
            time.sleep(0.05)
        pytest.fail(f'{what}: not within {tol} m of {ned} in {timeout} s (at {self.position()})'
                    f'; SITL said {self.texts[-5:]}')

    def close(self):
        self.stop.set()
        self.thread.join(timeout=5)
        self.conn.close()


def test_setpoint_stream_is_followed_in_guided(sitl, bag):
    port, monitor_port = sitl
    from demo_recorder.loader import load_demonstration
    from micrl_planner.cli.adapt_config import AdaptConfig
    from micrl_planner.cli.adapt_inputs import load_prior
    from micrl_planner.learning.methods import adapt
    from micrl_planner.planning.plan import make_plan

    demo = load_demonstration(bag)
    model = adapt('micrl', demo, load_prior(AdaptConfig(bag=str(bag))), seed=0)
    plan = make_plan(model.policy, np.array([*START, ARENA.altitude]), demo.layout, 8, 0.05,
                     demo.layout)
    assert plan.flyable
    mon = Monitor(monitor_port)
    try:
        mon.command(511, 32, 50_000)                  # LOCAL_POSITION_NED at 20 Hz
        t_boot = time.monotonic()
        assert mon.command(176, 1, 4) == 0            # DO_SET_MODE custom: GUIDED (4)
        # ArduPilot's own arming checks pass once its EKF has a position (GPS fix)
        while mon.command(400, 1) != 0:               # COMPONENT_ARM_DISARM: arm
            if time.monotonic() - t_boot > DEADLINE:
                pytest.fail(f'SITL would not arm: {mon.texts[-5:]}')
            time.sleep(0.5)
        armed_s, since_start = time.monotonic() - t_boot, time.monotonic() - STARTED[0]
        assert mon.command(22, 0, 0, 0, 0, 0, 0, ARENA.altitude) == 0   # NAV_TAKEOFF to 1 m
        mon.wait_near(np.array([0.0, 0.0, -ARENA.altitude]), 0.3, 60.0, 'the take-off')
        mon.param('SIM_SPEEDUP', 1)
        ned = geo.map_to_ned(plan.path, ORIGIN.yaw)
        start_ned = ned[0]
        # hold the plan's start first (the vehicle took off at home, the arena corner)
        hold = cfg(port, setpoint_rate_hz=10.0)
        mv.stream_setpoints(hold, np.repeat(plan.path[:1], 20, axis=0))
        reach_s = mon.wait_near(start_ned, 0.15, 30.0, 'the plan start')
        sent: list[float] = []
        n = mv.stream_setpoints(cfg(port), plan.path, on_send=lambda k, t: sent.append(t))
        t_end = sent[-1]
        final_s = mon.wait_near(ned[-1], 0.2, 20.0, 'the plan end')
        t_s = np.array(sent)
        track = [(t, p) for t, p in mon.ned if t_s[0] <= t <= t_end]
        assert n == len(plan.path) and len(track) > n // 2
        # lag: distance from the setpoint in force at each position sample to the vehicle
        lag = np.array([np.linalg.norm(p[:2] - ned[np.searchsorted(t_s, t, 'right') - 1][:2])
                        for t, p in track])
        steady = float(np.median(lag[len(lag) // 4:]))
        # the flown track stays close to the planned polyline (cross-track error)
        seg_a, seg_b = ned[:-1, :2], ned[1:, :2]

        def cross(p):
            ab = seg_b - seg_a
            u = np.clip(((p - seg_a) * ab).sum(1) / np.maximum((ab * ab).sum(1), 1e-12), 0, 1)
            return float(np.min(np.linalg.norm(seg_a + u[:, None] * ab - p, axis=1)))

        xte = max(cross(p[:2]) for _, p in track)
        alt = max(abs(p[2] - start_ned[2]) for _, p in track)
        speed = float(np.linalg.norm(track[-1][1][:2] - track[0][1][:2])
                      / (track[-1][0] - track[0][0]))
        FIGURES['GUIDED setpoint stream'] = (
            f'armed {since_start:.1f} s after SITL started (speedup {SPEEDUP}; '
            f'{armed_s:.1f} s of arm requests), start held after {reach_s:.1f} s more; '
            f'{n} setpoints at 10 Hz over {len(plan.path) * 0.1:.1f} m '
            f'({len(track)} LOCAL_POSITION_NED samples): steady lag {steady:.2f} m (= '
            f'{steady:.2f} s at 1 m/s), max lag {lag.max():.2f} m, max cross-track '
            f'{xte:.2f} m, max altitude error {alt:.2f} m, mean speed {speed:.2f} m/s, '
            f'end reached {final_s:.1f} s after the last setpoint')
        assert steady < 1.5 and xte < 0.5 and alt < 0.3
    finally:
        mon.command(400, 0, 21196, timeout=1.0)   # disarm
        mon.close()
    assert math.isfinite(steady)


def test_setpoints_across_three_replans_leave_no_gap(sitl, bag):
    """GUIDED, airborne: one SetpointStream follows the plan, is given three new paths while it
    flies (the way back, the plan again, the way back), never pauses over 0.3 s, and the
    vehicle ends at the last path's end."""
    from micrl_planner.vehicle.stream import SetpointStream

    port, monitor_port = sitl
    mon = Monitor(monitor_port)
    stream = SetpointStream(cfg(port, setpoint_rate_hz=10.0))
    try:
        mon.command(511, 32, 50_000)                  # LOCAL_POSITION_NED at 20 Hz
        t_boot = time.monotonic()
        assert mon.command(176, 1, 4) == 0            # GUIDED
        while mon.command(400, 1) != 0:               # arm (once its EKF has a position)
            if time.monotonic() - t_boot > DEADLINE:
                pytest.fail(f'SITL would not arm: {mon.texts[-5:]}')
            time.sleep(0.5)
        assert mon.command(22, 0, 0, 0, 0, 0, 0, ARENA.altitude) == 0    # take off where it is
        deadline = time.monotonic() + 60.0
        while mon.position() is None or -mon.position()[2] < 0.8 * ARENA.altitude:
            if time.monotonic() > deadline:
                pytest.fail(f'no take-off: at {mon.position()}; SITL said {mon.texts[-5:]}')
            time.sleep(0.05)
        mon.param('SIM_SPEEDUP', 1)
        leg = np.column_stack([np.full(31, 1.5), np.linspace(2.0, 5.0, 31),
                               np.full(31, ARENA.altitude)])
        stream.start()
        stream.follow(leg)
        paths = [leg[::-1], leg, leg[::-1]]
        for path in paths:                            # re-plans while the vehicle flies
            time.sleep(1.5)
            stream.follow(path)
        assert stream.wait_path(30.0) and stream.error is None
        end = geo.map_to_ned(paths[-1][-1:], ORIGIN.yaw)[0]
        settle = mon.wait_near(end, 0.3, 20.0, "the last path's end")
        gaps = np.diff(np.array(stream.times))
        FIGURES['GUIDED re-plans'] = (
            f'{stream.sent} setpoints on one link across 3 re-plans: largest gap '
            f'{gaps.max():.3f} s, median {np.median(gaps):.3f} s; at the last end '
            f'{settle:.1f} s after its last point was sent')
        assert gaps.max() < 0.3
    finally:
        stream.close()
        mon.command(400, 0, 21196, timeout=1.0)       # disarm
        mon.param('SIM_SPEEDUP', SPEEDUP)
        mon.close()


def test_guided_setpoints_agree_with_the_mission_about_the_origin(sitl_in_arena):
    """SITL's EKF origin is its home, START, not the arena corner: the SetpointStream reads it
    (GPS_GLOBAL_ORIGIN) and the vehicle flies to the map points themselves, 1.5 m up the y
    axis from START and back, where a LOCAL_NED stream about the arena corner would send it
    2.5 m off. It lands back at START (the next test arms there)."""
    from micrl_planner.vehicle.stream import SetpointStream

    port, monitor_port = sitl_in_arena
    mon = Monitor(monitor_port)
    stream = SetpointStream(cfg(port, setpoint_rate_hz=10.0))
    try:
        mon.command(511, 32, 50_000)                  # LOCAL_POSITION_NED at 20 Hz
        t_boot = time.monotonic()
        while mon.position() is None:                 # its EKF has an origin and a position
            if time.monotonic() - t_boot > DEADLINE:
                pytest.fail(f'no LOCAL_POSITION_NED from SITL: {mon.texts[-5:]}')
            mon.command(511, 32, 50_000)
            time.sleep(0.5)
        assert mon.command(176, 1, 4) == 0            # GUIDED
        while mon.command(400, 1) != 0:               # arm
            if time.monotonic() - t_boot > DEADLINE:
                pytest.fail(f'SITL would not arm: {mon.texts[-5:]}')
            time.sleep(0.5)
        while mon.command(22, 0, 0, 0, 0, 0, 0, ARENA.altitude) != 0:    # take off at START
            if time.monotonic() - t_boot > DEADLINE:
                pytest.fail(f'SITL would not take off: {mon.texts[-5:]}')
            mon.command(400, 1)                       # armed again if it disarmed meanwhile
            time.sleep(0.5)
        mon.wait_near(np.array([0.0, 0.0, -ARENA.altitude]), 0.3, 60.0, 'the take-off')
        stream.start()
        leg = np.column_stack([np.full(16, START[0]), START[1] + np.linspace(0.0, 1.5, 16),
                               np.full(16, ARENA.altitude)])
        stream.follow(leg)
        # about home (START), map point p is NED map_to_ned(p − START), by construction
        far = geo.map_to_ned(leg[-1:] - [*START, 0.0])[0]
        took = mon.wait_near(far, 0.3, 30.0, 'the leg end, 1.5 m north of home')
        stream.follow(leg[::-1])
        mon.wait_near(np.array([0.0, 0.0, -ARENA.altitude]), 0.3, 30.0, 'back at START')
        FIGURES['GUIDED about the EKF origin'] = (
            f'{stream.origin_note}; leg end reached {took:.1f} s after its stream began')
        # the corner's place about the EKF origin (SITL's first GPS fix at home: cm off)
        assert np.allclose(stream.placement.offset, [-2.0, -1.5, 0.0], atol=0.15), \
            stream.origin_note
    finally:
        stream.close()
        mon.command(176, 1, 9)                        # LAND where it is (START)
        deadline = time.monotonic() + 60.0
        while not any('Disarming' in m for m in mon.texts) and time.monotonic() < deadline:
            time.sleep(0.1)
        mon.close()


def test_mission_flown_in_auto_from_take_off_to_landing(sitl_in_arena, bag):
    """`adapt --once --mavlink … -p mavlink_start:=true`: the fence (the free arena, the
    obstacle excluded) enabled, the mission (take-off, 1 m/s, the waypoints, land) flown in
    AUTO by ArduCopter; its track stays within 0.5 m of the plan, inside the fence and out of
    the obstacle's zone, and it lands at the last waypoint."""
    port, monitor_port = sitl_in_arena
    mon = Monitor(monitor_port)
    listener = Listener()
    adapt = None
    try:
        mon.command(511, 32, 50_000)                  # LOCAL_POSITION_NED at 20 Hz
        mon.param('WPNAV_RADIUS', 10)                 # cm: pass each waypoint, cut no corner
        t0 = time.monotonic()
        adapt = adapt_proc(bag, port, 'mavlink_start:=true')
        listener.spin_until(lambda: listener.paths, DEADLINE, '/planner/path', [adapt])
        wps = path_points(listener.paths[0])
        assert adapt.p.wait(timeout=DEADLINE) == 0, adapt.output
        started_s = time.monotonic() - t0
        assert 'flying it' in adapt.output and 'with the obstacle excluded' in adapt.output
        # fly until it has landed: airborne (at speedup 10 it may be done already), disarmed
        deadline = time.monotonic() + DEADLINE
        flown = False
        while time.monotonic() < deadline:
            flown = flown or any(-p[2] > 0.8 * ARENA.altitude for _, p in list(mon.ned))
            if flown and any('Disarming' in t for t in mon.texts):
                break
            time.sleep(0.1)
        else:
            pytest.fail(f'not landed within {DEADLINE} s ({len(mon.ned)} positions, flown '
                        f'{flown}, at {mon.position()}); SITL said {mon.texts[-8:]}')
    finally:
        listener.close()
        if adapt is not None:
            adapt.kill()
    # LOCAL_POSITION_NED is about the EKF origin, home = START: back to map
    enu = np.array([[START[0] + p[1], START[1] + p[0], -p[2]] for _, p in mon.ned])
    air = enu[enu[:, 2] > 0.8 * ARENA.altitude]
    near_start = np.linalg.norm(air[:, :2] - wps[0, :2], axis=1) < 0.3
    track = air[int(np.argmax(near_start)):]                # from the plan's start on
    seg_a, seg_b = wps[:-1, :2], wps[1:, :2]
    ab = seg_b - seg_a

    def cross(q):
        u = np.clip(((q - seg_a) * ab).sum(1) / np.maximum((ab * ab).sum(1), 1e-12), 0, 1)
        return float(np.min(np.linalg.norm(seg_a + u[:, None] * ab - q, axis=1)))

    xte = max(cross(q[:2]) for q in track)
    x0, x1, y0, y1 = ARENA.free_bounds()
    inside = bool(((enu[:, 0] >= x0) & (enu[:, 0] <= x1) & (enu[:, 1] >= y0)
                   & (enu[:, 1] <= y1)).all())
    zone = ms.obstacle_polygon(LAYOUT)
    in_zone = bool(((enu[:, 0] > zone[0, 0]) & (enu[:, 0] < zone[1, 0])
                    & (enu[:, 1] > zone[0, 1]) & (enu[:, 1] < zone[2, 1])).any())
    end_err = float(np.linalg.norm(enu[-1, :2] - wps[-1, :2]))
    assert enu[-1, 2] < 0.2, enu[-1]                        # on the floor
    FIGURES['mission in AUTO'] = (
        f'adapt exited 0 {started_s:.1f} s after it started (armed, AUTO, MISSION_START); '
        f'{len(enu)} positions, {len(track)} airborne from the plan start: max cross-track '
        f'{xte:.2f} m, inside the fence {inside}, in the obstacle zone {in_zone}, landed '
        f'{end_err:.2f} m from the last waypoint')
    mon.close()
    assert xte < 0.5 and inside and not in_zone and end_err < 0.5

