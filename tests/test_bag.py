"""demo_recorder.bag: the bags we write, read back by rosbags and by mcap independently."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import serialize_message
from rosbags.interfaces import QosDurability
from rosbags.rosbag2 import Reader

from demo_recorder.bag import (
    GENERATED_EPOCH_NS,
    LATCHED_QOS,
    MARKERS_TOPIC,
    MARKERS_TYPE,
    POSE_QOS,
    POSE_TOPIC,
    POSE_TYPE,
    STEP_PERIOD_NS,
    BagWriter,
    WriteError,
    bag_sha256,
    write_episode_bag,
)
from demo_recorder.loader import read_poses
from drone_sim.arena import ARENA, Event, Layout, headings
from drone_sim.episode import Episode
from drone_sim.errors import MicrlError
from drone_sim.ros_msgs import markers_layout, pose_msg

LAYOUT = Layout(goal=(3.5, 10.5), obstacle=(0.6, 4.4))


def synthetic_episode(actions=(2,) * 20 + (1,) * 5 + (2,) * 10) -> Episode:
    """A flight of exact 0.1 m steps along the given heading indices (8 headings)."""
    h = headings(8)
    path = np.cumsum(np.vstack([[3.5, 1.0, 1.0], ARENA.step * h[list(actions)]]), axis=0)
    return Episode(layout=LAYOUT, path=path, actions=np.array(actions), event=Event.GOAL)


def mcap_messages(path):
    with open(path, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        return [(s, c, m, d) for s, c, m, d in reader.iter_decoded_messages()]


def test_episode_bag_read_back_by_rosbags_and_mcap(tmp_path):
    ep = synthetic_episode()
    bag = write_episode_bag(tmp_path / 'demo', ep)
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())
    meta = meta['rosbag2_bagfile_information']
    assert meta['version'] == 9 and meta['storage_identifier'] == 'mcap'
    assert meta['relative_file_paths'] == ['demo.mcap']
    assert meta['message_count'] == len(ep.path) + 1

    from demo_recorder.bag import typestore
    ts = typestore()
    with Reader(bag) as r:
        conns = {c.topic: c for c in r.connections}
        assert conns[POSE_TOPIC].msgtype == POSE_TYPE
        assert conns[MARKERS_TOPIC].msgtype == MARKERS_TYPE
        assert conns[MARKERS_TOPIC].ext.serialization_format == 'cdr'
        latched = conns[MARKERS_TOPIC].ext.offered_qos_profiles
        assert latched[0].durability == QosDurability.TRANSIENT_LOCAL and latched[0].depth == 1
        assert conns[POSE_TOPIC].ext.offered_qos_profiles[0].durability == QosDurability.VOLATILE
        poses, stamps = [], []
        for c, t, data in r.messages(connections=[conns[POSE_TOPIC]]):
            msg = ts.deserialize_cdr(data, c.msgtype)
            p = msg.pose.position
            poses.append((p.x, p.y, p.z))
            stamps.append((t, msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec))
    np.testing.assert_allclose(poses, ep.path, atol=1e-12)
    assert [t for t, _ in stamps] == [GENERATED_EPOCH_NS + k * STEP_PERIOD_NS
                                      for k in range(len(ep.path))]
    assert all(t == s for t, s in stamps)

    msgs = mcap_messages(bag / 'demo.mcap')
    by_topic = {}
    for schema, channel, _, decoded in msgs:
        assert schema.encoding == 'ros2msg' and channel.message_encoding == 'cdr'
        by_topic.setdefault(channel.topic, []).append((schema, channel, decoded))
    assert by_topic[POSE_TOPIC][0][0].name == POSE_TYPE
    assert b'transient_local' in by_topic[MARKERS_TOPIC][0][1].metadata[
        'offered_qos_profiles'].encode()
    xyz = [(d.pose.position.x, d.pose.position.y, d.pose.position.z)
           for _, _, d in by_topic[POSE_TOPIC]]
    np.testing.assert_allclose(xyz, ep.path, atol=1e-12)
    assert by_topic[POSE_TOPIC][0][2].header.frame_id == 'map'
    layout = markers_layout(by_topic[MARKERS_TOPIC][0][2])
    np.testing.assert_allclose(layout.goal + layout.obstacle, LAYOUT.goal + LAYOUT.obstacle,
                               atol=1e-12)


def ros_type_hash(msgtype: str) -> str:
    """The RIHS01 hash ROS's own generator (rosidl) wrote for a type, in its share folder
    (under AMENT_PREFIX_PATH, or the venv where the ROS wheels put it)."""
    import json
    import os
    import pathlib
    import sys

    pkg, kind, name = msgtype.split('/')
    prefixes = [*filter(None, os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)),
                sys.prefix]
    path = next(f for p in prefixes
                if (f := pathlib.Path(p, 'share', pkg, kind, f'{name}.json')).is_file())
    desc = json.loads(path.read_text())
    return next(h['hash_string'] for h in desc['type_hashes'] if h['type_name'] == msgtype)


def test_bag_says_jazzy_carries_type_hashes_and_starts_at_the_epoch(tmp_path):
    """What rosbag2 on Jazzy writes: ros_distro jazzy, each MCAP channel's topic_type_hash
    (equal to rosidl's own hash of the type); generated stamps from the fixed 2024 epoch."""
    import datetime

    bag = write_episode_bag(tmp_path / 'demo', synthetic_episode())
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['ros_distro'] == 'jazzy'
    start = meta['starting_time']['nanoseconds_since_epoch']
    assert start == GENERATED_EPOCH_NS
    assert datetime.datetime.fromtimestamp(start / 1e9, datetime.UTC).isoformat() == \
        '2024-01-01T00:00:00+00:00'
    hashes = {t['topic_metadata']['type']: t['topic_metadata']['type_description_hash']
              for t in meta['topics_with_message_count']}
    with open(bag / 'demo.mcap', 'rb') as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        embedded = [m for m in reader.iter_metadata() if m.name == 'rosbag2']
    channels = list(summary.channels.values())
    assert {c.topic for c in channels} == {POSE_TOPIC, MARKERS_TOPIC}
    for c in channels:
        msgtype = summary.schemas[c.schema_id].name
        assert c.metadata['topic_type_hash'] == ros_type_hash(msgtype) == hashes[msgtype]
        assert c.metadata['topic_type_hash'].startswith('RIHS01_')
        assert 'offered_qos_profiles' in c.metadata
    assert summary.statistics.message_start_time == GENERATED_EPOCH_NS
    inner = yaml.safe_load(embedded[0].metadata['serialized_metadata'])
    assert inner['ros_distro'] == 'jazzy'
    with Reader(bag) as r:
        assert r.start_time == GENERATED_EPOCH_NS
        assert {c.msgtype: c.digest for c in r.connections} == hashes


def test_same_episode_same_bytes(tmp_path):
    ep = synthetic_episode()
    a = write_episode_bag(tmp_path / 'a' / 'demo', ep)
    b = write_episode_bag(tmp_path / 'b' / 'demo', ep)
    assert bag_sha256(a) == bag_sha256(b)
    other = write_episode_bag(tmp_path / 'c' / 'demo', synthetic_episode((2,) * 21))
    assert bag_sha256(other) != bag_sha256(a)


def test_checksum_sees_one_flipped_byte(tmp_path):
    bag = write_episode_bag(tmp_path / 'demo', synthetic_episode())
    before = bag_sha256(bag)
    raw = bytearray((bag / 'demo.mcap').read_bytes())
    raw[len(raw) // 2] ^= 0x01
    (bag / 'demo.mcap').write_bytes(bytes(raw))
    assert bag_sha256(bag) != before


def test_never_overwrites(tmp_path):
    bag = write_episode_bag(tmp_path / 'demo', synthetic_episode())
    before = bag_sha256(bag)
    with pytest.raises(FileExistsError, match='exists already'):
        write_episode_bag(bag, synthetic_episode((2,) * 3))
    with pytest.raises(FileExistsError):
        BagWriter(tmp_path / 'demo')
    assert bag_sha256(bag) == before


def test_streaming_writer_readable_up_to_last_flush(tmp_path):
    """A copy of the directory taken between flushes is what a SIGKILL would leave."""
    bag = BagWriter(tmp_path / 'live', flush_period_s=None).open()
    marks = bag.add_topic(MARKERS_TOPIC, MARKERS_TYPE, [LATCHED_QOS])
    poses = bag.add_topic(POSE_TOPIC, POSE_TYPE, [POSE_QOS])
    from drone_sim.ros_msgs import layout_markers
    bag.write(marks, 0, serialize_message(layout_markers(LAYOUT)))
    snapshots = []
    for k in range(300):
        bag.write(poses, k, serialize_message(pose_msg(1.0, 1.0 + k * 1e-3, 1.0, k)))
        if k in (99, 199):
            bag.flush()
        if k in (150, 250):  # mid-way between flushes: the unflushed poses are lost
            shutil.copytree(bag.path, tmp_path / f'crash_{k}')
            snapshots.append((tmp_path / f'crash_{k}', k - 50))
    bag.close()
    snapshots.append((bag.path, 300))
    for where, expected in snapshots:
        with Reader(where) as r:
            stamps = [t for c, t, _ in r.messages() if c.topic == POSE_TOPIC]
            assert {c.topic for c in r.connections} == {POSE_TOPIC, MARKERS_TOPIC}
        assert stamps == list(range(expected)), where
        msgs = mcap_messages(where / 'live.mcap')
        assert [m.log_time for _, c, m, _ in msgs if c.topic == POSE_TOPIC] == stamps
        t_ns, xyz, layout = read_poses(where)          # our loader reads it as well
        assert t_ns.tolist() == stamps and xyz.shape == (expected, 3) and layout is not None
        assert sum(c.topic == MARKERS_TOPIC for _, c, _, _ in msgs) == 1


def test_recover_a_recording_torn_mid_chunk(tmp_path):
    """A kill during a flush's own write leaves a torn chunk; recover_bag keeps whole ones."""
    from demo_recorder.bag import recover_bag

    bag = BagWriter(tmp_path / 'live', flush_period_s=None).open()
    marks = bag.add_topic(MARKERS_TOPIC, MARKERS_TYPE, [LATCHED_QOS])
    poses = bag.add_topic(POSE_TOPIC, POSE_TYPE, [POSE_QOS])
    from drone_sim.ros_msgs import layout_markers
    bag.write(marks, 0, serialize_message(layout_markers(LAYOUT)))
    for k in range(300):
        bag.write(poses, k + 1, serialize_message(pose_msg(1.0, 1.0 + k * 1e-3, 1.0, k)))
        if k == 199:
            bag.flush()
            torn_at = bag._writer.storage.bio.tell() + 500   # inside the next chunk
    bag.flush()
    shutil.copytree(bag.path, tmp_path / 'torn')
    bag.close()
    mcap = tmp_path / 'torn' / 'live.mcap'
    mcap.write_bytes(mcap.read_bytes()[:torn_at])
    with pytest.raises(Exception, match='magic'):
        with Reader(tmp_path / 'torn') as r:
            list(r.messages())
    assert recover_bag(tmp_path / 'torn', tmp_path / 'saved') == 201
    with Reader(tmp_path / 'saved') as r:
        got = [(c.topic, t) for c, t, _ in r.messages()]
        qos = {c.topic: c.ext.offered_qos_profiles for c in r.connections}
    assert got == [(MARKERS_TOPIC, 0)] + [(POSE_TOPIC, k + 1) for k in range(200)]
    assert qos[MARKERS_TOPIC] == [LATCHED_QOS] and qos[POSE_TOPIC] == [POSE_QOS]
    with pytest.raises(FileExistsError):
        recover_bag(tmp_path / 'torn', tmp_path / 'saved')


def test_record_recover_command(tmp_path):
    import subprocess
    import sys

    bag = write_episode_bag(tmp_path / 'demo', synthetic_episode())
    mcap = bag / 'demo.mcap'
    mcap.write_bytes(mcap.read_bytes()[:-200])          # summary and footer gone
    cmd = [sys.executable, '-m', 'demo_recorder.record_cli', '--recover', str(bag),
           '--out', str(tmp_path / 'saved')]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert f'recovered {len(synthetic_episode().path) + 1} messages' in r.stdout
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert again.returncode == 2 and 'exists already' in again.stderr
    assert 'Traceback' not in again.stderr


def test_a_failed_write_names_the_bag_and_keeps_the_flushed_part(tmp_path):
    """ENOSPC mid-recording: WriteError 'BAG: cannot write: No space left on device' (an
    OSError and a MicrlError), the writer aborts, and the bag holds what was flushed."""
    import errno

    path = tmp_path / 'full'
    bag = BagWriter(path, flush_period_s=None).open()
    poses = bag.add_topic(POSE_TOPIC, POSE_TYPE, [POSE_QOS])
    for k in range(50):
        bag.write(poses, k, serialize_message(pose_msg(1.0, 1.0, 1.0, k)))
    bag.flush()

    def disk_full(*_):
        raise OSError(errno.ENOSPC, 'No space left on device')
    bag._writer.storage.write = disk_full
    with pytest.raises(WriteError) as info:
        bag.write(poses, 50, serialize_message(pose_msg(1.0, 1.0, 1.0, 50)))
    assert str(info.value) == f'{path}: cannot write: No space left on device'
    assert isinstance(info.value, OSError) and isinstance(info.value, MicrlError)
    assert bag.failed
    with pytest.raises(WriteError, match='earlier write failed'):
        bag.write(poses, 51, b'')
    bag.flush()
    bag.close()                                          # both no-ops now
    with Reader(path) as r:
        assert [t for _, t, _ in r.messages()] == list(range(50))


def test_episode_bags_store_the_qos_the_sim_offers():
    """POSE_QOS / LATCHED_QOS are drone_sim.interfaces' STREAM / LATCHED, the profiles the sim
    publishes with (one definition), and importing the bag modules loads no rclpy."""
    import subprocess
    import sys

    from conftest import ros_env

    from drone_sim.interfaces import latched_qos, stream_qos

    for stored, profile in ((POSE_QOS, stream_qos()), (LATCHED_QOS, latched_qos())):
        assert stored.depth == profile.depth
        assert stored.reliability.name == profile.reliability.name
        assert stored.durability.name == profile.durability.name
    code = ('import sys; import demo_recorder.bag, demo_recorder.loader; '
            'print("rclpy" in sys.modules)')
    out = subprocess.run([sys.executable, '-c', code], env=ros_env(), capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0 and out.stdout.strip() == 'False', out.stderr


def test_installed_message_types_are_learnt_with_what_they_nest(tmp_path, monkeypatch):
    """A lab's own package (a type nesting another of its own and a Jazzy one) is learnt from
    its installed .msg files; a type that is not installed is one line naming the file."""
    from demo_recorder.bag import typestore
    from demo_recorder.msgtypes import learn

    share = tmp_path / 'share'
    (share / 'ament_index/resource_index/packages').mkdir(parents=True)
    (share / 'ament_index/resource_index/packages/lab_msgs').touch()
    (share / 'lab_msgs/msg').mkdir(parents=True)
    (share / 'lab_msgs/msg/Track.msg').write_text('std_msgs/Header header\nFix[] fixes\n')
    (share / 'lab_msgs/msg/Fix.msg').write_text('float64[3] xyz\nuint8 quality\n')
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(tmp_path))
    assert learn('lab_msgs/msg/Track') is None and learn('lab_msgs/msg/Track') is None
    ts = typestore()
    assert {'lab_msgs/msg/Track', 'lab_msgs/msg/Fix'} <= set(ts.fielddefs)
    assert ts.hash_rihs01('lab_msgs/msg/Track').startswith('RIHS01_')
    assert learn('lab_msgs/msg/Missing') == (
        f'lab_msgs/msg/Missing: {share}/lab_msgs/msg/Missing.msg is not installed')
    assert 'package nosuch_msgs is not in the ament index' in learn('nosuch_msgs/msg/X')
    assert learn('lab_msgs/srv/Do') == 'lab_msgs/srv/Do is not a message type (pkg/msg/Name)'
