"""`record` as a real node over DDS: clean stop, SIGKILL mid-recording, no overwrite, the
'recording' line only once subscribed, a full disk as one line."""

from __future__ import annotations

import os
import pathlib
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import yaml
from conftest import executable, ros_env
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.interfaces import QosDurability
from rosbags.rosbag2 import Reader

from demo_recorder.bag import MARKERS_TOPIC, POSE_TOPIC, typestore
from drone_sim.arena import Layout

pytestmark = pytest.mark.ros

LAYOUT = Layout(goal=(2.5, 10.2), obstacle=(3.0, 4.6))
RATE = 200.0


@pytest.fixture
def publisher():
    """An rclpy node in this process with a latched /arena/markers and a reliable /drone/pose."""
    import rclpy
    from geometry_msgs.msg import PoseStamped
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from visualization_msgs.msg import MarkerArray

    from drone_sim.ros_msgs import layout_markers

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node('test_record_publisher', context=ctx)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    markers = node.create_publisher(MarkerArray, MARKERS_TOPIC, latched)
    poses = node.create_publisher(PoseStamped, POSE_TOPIC,
                                  QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    markers.publish(layout_markers(LAYOUT))   # before the recorder exists: must still arrive
    yield node, poses
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)


def start_recorder(out, *extra):
    return subprocess.Popen([sys.executable, str(executable('demo_recorder', 'record')),
                             '--out', str(out), *extra], env=ros_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def wait_subscribed(pub, proc, deadline_s=20.0):
    deadline = time.monotonic() + deadline_s
    while pub.get_subscription_count() < 1:
        if proc.poll() is not None:
            pytest.fail(f'recorder exited early: {proc.stdout.read()}')
        if time.monotonic() > deadline:
            proc.kill()
            pytest.fail(f'recorder did not subscribe within {deadline_s} s')
        time.sleep(0.05)
    time.sleep(0.3)   # let the reliable match settle on both sides


def publish_for(pub, seconds, start=0):
    """Publish pose i (stamp = i ns) at RATE Hz; returns the next index."""
    from drone_sim.ros_msgs import pose_msg

    n = int(seconds * RATE)
    t0 = time.monotonic()
    for i in range(start, start + n):
        while time.monotonic() < t0 + (i - start) / RATE:
            time.sleep(0.0005)
        pub.publish(pose_msg(3.5, 1.0 + 0.001 * (i % 1000), 1.0, i))
    return start + n


def read_rosbags(bag):
    ts = typestore()
    with Reader(bag) as r:
        conns = {c.topic: c for c in r.connections}
        stamps = [ts.deserialize_cdr(d, c.msgtype).header.stamp.nanosec
                  for c, _, d in r.messages(connections=[conns[POSE_TOPIC]])]
        markers = [ts.deserialize_cdr(d, c.msgtype)
                   for c, _, d in r.messages(connections=[conns[MARKERS_TOPIC]])]
    return conns, stamps, markers


def read_mcap(bag):
    with open(next(bag.glob('*.mcap')), 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        out = {}
        for _, channel, _, msg in reader.iter_decoded_messages():
            out.setdefault(channel.topic, []).append(msg)
    return out


@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM])
def test_record_clean_stop_keeps_everything(tmp_path, publisher, signum):
    node, pub = publisher
    out = tmp_path / 'clean'
    before_ns = time.time_ns()
    proc = start_recorder(out)
    try:
        wait_subscribed(pub, proc)
        n = publish_for(pub, 1.5)
        time.sleep(0.5)
        proc.send_signal(signum)
        log, _ = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, log
    conns, stamps, markers = read_rosbags(out)
    assert stamps == list(range(n))
    assert len(markers) == 1
    from drone_sim.ros_msgs import markers_layout
    got = markers_layout(markers[0])
    np.testing.assert_allclose(got.goal + got.obstacle, LAYOUT.goal + LAYOUT.obstacle,
                               atol=1e-9)
    offered = conns[MARKERS_TOPIC].ext.offered_qos_profiles
    assert offered and offered[0].durability == QosDurability.TRANSIENT_LOCAL
    assert conns[POSE_TOPIC].ext.offered_qos_profiles[0].durability == QosDurability.VOLATILE
    by_topic = read_mcap(out)
    assert [m.header.stamp.nanosec for m in by_topic[POSE_TOPIC]] == stamps
    assert len(by_topic[MARKERS_TOPIC]) == 1
    meta = yaml.safe_load((out / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['ros_distro'] == 'jazzy'      # real receive times, not 1970 or a fixed epoch
    assert before_ns <= meta['starting_time']['nanoseconds_since_epoch'] <= time.time_ns()


def test_record_sigkill_loses_at_most_one_second(tmp_path, publisher):
    node, pub = publisher
    out = tmp_path / 'killed'
    proc = start_recorder(out)
    try:
        wait_subscribed(pub, proc)
        n = publish_for(pub, 2.7)
        os.kill(proc.pid, signal.SIGKILL)       # mid-stream, no chance to close the bag
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL
    assert (out / 'metadata.yaml').is_file()
    conns, stamps, markers = read_rosbags(out)
    assert len(markers) == 1
    # A gap-free prefix of what was published, missing at most one second at the end.
    assert stamps == list(range(len(stamps)))
    assert len(stamps) >= n - RATE, (len(stamps), n)
    by_topic = read_mcap(out)
    assert [m.header.stamp.nanosec for m in by_topic[POSE_TOPIC]] == stamps
    assert len(by_topic[MARKERS_TOPIC]) == 1


def test_record_never_overwrites(tmp_path):
    out = tmp_path / 'exists'
    out.mkdir()
    (out / 'keep.txt').write_text('mine')
    proc = start_recorder(out)
    log, _ = proc.communicate(timeout=30)
    assert proc.returncode == 2
    lines = [ln for ln in log.strip().splitlines() if ln]
    assert any(str(out) in ln and 'exists already' in ln for ln in lines), log
    assert 'Traceback' not in log
    assert sorted(p.name for p in out.iterdir()) == ['keep.txt']


def test_record_params_file_and_duration(tmp_path, publisher):
    """The shipped config/record.yaml loads; -p overrides it; duration stops the node itself."""
    from conftest import INSTALL

    node, pub = publisher
    params = INSTALL / 'demo_recorder' / 'share' / 'demo_recorder' / 'config' / 'record.yaml'
    assert params.is_file()
    out = tmp_path / 'timed'
    proc = start_recorder(out, '--ros-args', '--params-file', str(params),
                          '-p', 'duration:=2.0', '-p', "topics:=['/drone/pose']")
    try:
        wait_subscribed(pub, proc)
        n = publish_for(pub, 0.5)
        log, _ = proc.communicate(timeout=20)        # ends on its own 2 s after subscribing
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, log
    conns, stamps, _ = read_rosbags_topics(out)
    assert set(conns) == {POSE_TOPIC}                # markers not asked for: not recorded
    assert stamps == list(range(n))


def read_rosbags_topics(bag):
    ts = typestore()
    with Reader(bag) as r:
        conns = {c.topic: c for c in r.connections}
        stamps = [ts.deserialize_cdr(d, c.msgtype).header.stamp.nanosec
                  for c, _, d in r.messages() if c.topic == POSE_TOPIC]
    return conns, stamps, None


def read_log(proc) -> list[str]:
    """Collect the recorder's output lines in a thread; returns the (growing) list."""
    lines = []

    def read():
        for line in proc.stdout:
            lines.append(line.rstrip('\n'))
    threading.Thread(target=read, daemon=True).start()
    return lines


def wait_line(lines, phrase, proc, deadline_s=20.0) -> int:
    """Index of the first output line containing phrase (fails if the recorder exits)."""
    deadline = time.monotonic() + deadline_s
    while True:
        hits = [i for i, ln in enumerate(lines) if phrase in ln]
        if hits:
            return hits[0]
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            pytest.fail(f'no {phrase!r} line: {lines}')
        time.sleep(0.001)


def record_while(out, args, topics, publish):
    """Start the recorder with ``args``, wait until it records each of ``topics``, call
    ``publish()``, then end it with SIGINT; (the ended process, its log lines)."""
    proc = start_recorder(out, *args)
    try:
        lines = read_log(proc)
        for topic in topics:
            wait_line(lines, f']: recording {topic}', proc)
        publish()
        time.sleep(0.5)
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    return proc, lines


def test_recording_line_means_the_next_message_is_kept(tmp_path, publisher):
    """'recording /drone/pose' comes only once the subscription matched the publisher: the
    very first pose published right after that line is in the bag."""
    node, pub = publisher
    out = tmp_path / 'ready'
    sent = []
    proc, lines = record_while(out, ('--topics', POSE_TOPIC), (POSE_TOPIC,),
                               lambda: sent.append(publish_for(pub, 0.5)))  # no settling wait
    n = sent[0]
    at = wait_line(lines, f']: recording {POSE_TOPIC}', proc)
    assert proc.returncode == 0, lines
    _, stamps, _ = read_rosbags_topics(out)
    assert stamps == list(range(n))
    waiting = wait_line(lines, 'waiting for publishers', proc)
    assert waiting < at and len([ln for ln in lines if ']: recording' in ln]) == 1, lines


def test_a_full_disk_ends_the_recording_with_one_line(tmp_path, publisher):
    """A file-size limit (EFBIG, as ENOSPC would): record stops itself, exit 2, and the one
    non-log line on stderr names the bag; no traceback."""
    import resource

    def small_files():
        resource.setrlimit(resource.RLIMIT_FSIZE, (32768, resource.RLIM_INFINITY))

    node, pub = publisher
    out = tmp_path / 'full'
    proc = subprocess.Popen([sys.executable, str(executable('demo_recorder', 'record')),
                             '--out', str(out), '--topics', POSE_TOPIC], env=ros_env(),
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            preexec_fn=small_files)
    try:
        wait_subscribed(pub, proc)
        i = 0
        deadline = time.monotonic() + 30
        while proc.poll() is None and time.monotonic() < deadline:   # about 1 s of poses
            i = publish_for(pub, 0.1, start=i)
        err = proc.stderr.read()
        proc.wait(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 2, err
    assert 'Traceback' not in err
    errors = [ln for ln in err.splitlines() if not ln.startswith('[')]  # not log lines
    assert errors == [f'record: {out}: cannot write: File too large'], err
    assert 'closed' not in err


def test_record_under_a_namespace_stores_the_namespaced_names(tmp_path):
    """`--ros-args -r __ns:=/uav1`: the default (relative) topics resolve to /uav1/drone/pose
    and /uav1/arena/markers, the bag holds those names, and the loader finds the poses and
    the layout there."""
    import rclpy
    from geometry_msgs.msg import PoseStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from visualization_msgs.msg import MarkerArray

    from demo_recorder.loader import load_demonstration
    from drone_sim import interfaces
    from drone_sim.ros_msgs import layout_markers, pose_msg

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node('test_record_uav1', namespace='/uav1', context=ctx)
    try:
        node.create_publisher(MarkerArray, interfaces.MARKERS_TOPIC,
                              interfaces.latched_qos()).publish(layout_markers(LAYOUT))
        pub = node.create_publisher(PoseStamped, interfaces.POSE_TOPIC,
                                    QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
        out = tmp_path / 'uav1'

        def publish():
            for k in range(20):
                pub.publish(pose_msg(3.5, 1.0 + 0.1 * k, 1.0, k))
                time.sleep(0.01)
        proc, lines = record_while(out, ('--ros-args', '-r', '__ns:=/uav1'),
                                   ('/uav1/arena/markers', '/uav1/drone/pose'), publish)
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    assert proc.returncode == 0, lines
    with Reader(out) as r:
        assert {c.topic for c in r.connections} == {'/uav1/drone/pose', '/uav1/arena/markers'}
    demo = load_demonstration(out)
    assert len(demo) == 19 and demo.layout is not None
    np.testing.assert_allclose(demo.layout.goal + demo.layout.obstacle,
                               LAYOUT.goal + LAYOUT.obstacle, atol=1e-9)


def test_record_writes_px4_odometry_with_its_schema_read_back_by_independent_readers(
        tmp_path, monkeypatch):
    """px4_msgs/VehicleOdometry is outside rosbags' Jazzy store: the recorder learns it from
    the installed .msg, so the bag carries its schema and rosidl's type hash; rosbags'
    AnyReader (types from the bag alone) and mcap's decoder both read the poses back."""
    import json

    import rclpy
    from px4_msgs.msg import VehicleOdometry
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from rosbags.highlevel import AnyReader

    topic = '/fmu/out/vehicle_odometry'
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node('test_record_px4', context=ctx)
    pub = node.create_publisher(VehicleOdometry, topic, QoSProfile(
        depth=1, reliability=ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL))
    out = tmp_path / 'px4'

    def publish():
        for k in range(30):
            msg = VehicleOdometry(timestamp=1000 * k, pose_frame=VehicleOdometry.POSE_FRAME_NED)
            msg.position = [0.1 * k, -0.2, -1.0]
            msg.q = [1.0, 0.0, 0.0, 0.0]
            pub.publish(msg)
            time.sleep(0.02)
    try:
        proc, lines = record_while(out, ('--topics', topic, 'drone/pose'), (topic,), publish)
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    assert proc.returncode == 0, lines
    with AnyReader([out]) as r:
        (conn,) = r.connections
        got = [r.deserialize(d, c.msgtype) for c, _, d in r.messages()]
    from ament_index_python.packages import get_package_share_directory

    monkeypatch.setenv('AMENT_PREFIX_PATH', ros_env()['AMENT_PREFIX_PATH'])
    share = json.loads((pathlib.Path(get_package_share_directory('px4_msgs'))
                        / 'msg/VehicleOdometry.json').read_text())
    assert conn.digest == share['type_hashes'][0]['hash_string']
    assert len(got) >= 25 and all(m.pose_frame == 1 for m in got)
    assert [round(float(m.position[0]), 3) for m in got[:3]] == [0.0, 0.1, 0.2]
    decoded = read_mcap(out)[topic]
    assert [int(m.timestamp) for m in decoded] == [int(m.timestamp) for m in got]
