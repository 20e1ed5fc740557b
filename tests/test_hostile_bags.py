"""Bags built to hurt the reader: FIFOs, decompression bombs, oversized files, odd metadata,
poses in another frame or stamped backwards. Each is one BagError line, at once, in bounded
memory (the bombs are read in a child process under an address-space cap, its peak resident
memory measured)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from conftest import executable, ros_env

from demo_recorder.bag import POSE_TOPIC, POSE_TYPE, write_pose_bag
from demo_recorder.loader import BagError, load_demonstration
from demo_recorder.mcap_read import MAX_BAG_BYTES
from drone_sim.arena import Layout

LAYOUT = Layout(goal=(3.5, 10.5), obstacle=(0.6, 4.4))
#: A bomb unpacks to this (bytes): twice what a bag may unpack to in all.
BOMB_BYTES = 2 * MAX_BAG_BYTES


def good_bag(path, n=20):
    t = np.arange(n) * 10**8
    xyz = np.column_stack([np.full(n, 3.5), 1.0 + 0.1 * np.arange(n), np.ones(n)])
    return write_pose_bag(path, t, xyz, LAYOUT)


@pytest.fixture(autouse=True)
def _alarm():
    """A read that blocks fails the test after 20 s instead of hanging the suite."""
    def fail(signum, frame):
        raise TimeoutError('the reader blocked')
    old = signal.signal(signal.SIGALRM, fail)
    signal.alarm(20)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, old)


def refused(path, words: str) -> str:
    with pytest.raises(BagError) as info:
        load_demonstration(path)
    text = str(info.value)
    assert '\n' not in text and words in text, text
    return text


def test_a_fifo_is_refused_where_a_bag_file_goes(tmp_path):
    bare = tmp_path / 'bare.mcap'
    os.mkfifo(bare)
    refused(bare, 'not a regular file')
    folder = tmp_path / 'folder'
    folder.mkdir()
    os.mkfifo(folder / 'folder_0.mcap')
    refused(folder, 'not a regular file')
    named = good_bag(tmp_path / 'named')
    mcap = next(named.glob('*.mcap'))
    mcap.unlink()
    os.mkfifo(mcap)
    refused(named, 'not a regular file')
    meta = good_bag(tmp_path / 'meta') / 'metadata.yaml'
    meta.unlink()
    os.mkfifo(meta)
    refused(meta.parent, 'metadata metadata.yaml: not a regular file')


def test_adapt_refuses_a_fifo_bag_in_one_line(tmp_path):
    os.mkfifo(tmp_path / 'f.mcap')
    out = subprocess.run([str(executable('micrl_planner', 'adapt')), str(tmp_path / 'f.mcap'),
                          '--once'], capture_output=True, text=True, timeout=60, env=ros_env())
    assert out.returncode == 2 and out.stderr.count('\n') == 1, out.stderr
    assert 'not a regular file' in out.stderr


@pytest.mark.parametrize('value', ['null', '7', '{a: 1}', '[7]'])
def test_metadata_file_list_of_the_wrong_type(tmp_path, value):
    bag = good_bag(tmp_path / 'b')
    meta = bag / 'metadata.yaml'
    text = meta.read_text()
    start = text.index('relative_file_paths:')
    end = text.index('\n', text.index('- ', start))
    meta.write_text(text[:start] + f'relative_file_paths: {value}' + text[end:])
    refused(bag, 'unreadable metadata.yaml')


def test_a_huge_metadata_file_is_not_read(tmp_path):
    bag = good_bag(tmp_path / 'b')
    with open(bag / 'metadata.yaml', 'ab') as f:
        f.truncate(2 * 2**20)
    refused(bag, 'more than the 1048576 read')


def test_a_bag_file_past_the_bound_is_not_read(tmp_path):
    sparse = tmp_path / 'big.mcap'
    with open(sparse, 'wb') as f:
        f.truncate(MAX_BAG_BYTES + 1)
    refused(sparse, f'more than the {MAX_BAG_BYTES} read')


def _rewrite_poses(src, dst, frame=None, reverse_stamps=False):
    """A copy of bag ``src``'s poses into ``dst``: another frame_id, or header stamps
    reversed against the log times."""
    from rosbags.typesys import Stores, get_typestore

    from demo_recorder.bag import BagWriter
    from demo_recorder.loader import read_poses

    t, xyz, layout = read_poses(src)
    ts = get_typestore(Stores.ROS2_JAZZY)
    Pose = ts.types[POSE_TYPE]
    Header, Time = ts.types['std_msgs/msg/Header'], ts.types['builtin_interfaces/msg/Time']
    P, Q = ts.types['geometry_msgs/msg/Point'], ts.types['geometry_msgs/msg/Quaternion']
    G = ts.types['geometry_msgs/msg/Pose']
    stamps = t[::-1] if reverse_stamps else t
    with BagWriter(dst, flush_period_s=None) as bag:
        c = bag.add_topic(POSE_TOPIC, POSE_TYPE, [])
        for k in range(len(t)):
            s = int(stamps[k])
            msg = Pose(header=Header(stamp=Time(sec=s // 10**9, nanosec=s % 10**9),
                                     frame_id='map' if frame is None else frame),
                       pose=G(position=P(x=xyz[k, 0], y=xyz[k, 1], z=xyz[k, 2]),
                              orientation=Q(x=0.0, y=0.0, z=0.0, w=1.0)))
            bag.write(c, int(t[k]), bytes(ts.serialize_cdr(msg, POSE_TYPE)))
    return bag.path


@pytest.mark.parametrize('frame, words', [('odom', "frame 'odom', expected 'map'"),
                                          ('', 'no frame_id (empty)')])
def test_poses_in_another_frame_are_refused(tmp_path, frame, words):
    bag = _rewrite_poses(good_bag(tmp_path / 'b'), tmp_path / 'odom', frame=frame)
    refused(bag, words)


def test_poses_stamped_backwards_are_refused(tmp_path):
    src = good_bag(tmp_path / 'b')
    assert len(load_demonstration(_rewrite_poses(src, tmp_path / 'same'))) == 19
    refused(_rewrite_poses(src, tmp_path / 'rev', reverse_stamps=True),
            "header stamps and the bag's log times disagree")


BOMB = textwrap.dedent('''
    import resource, sys
    from mcap.data_stream import RecordBuilder
    from mcap.records import Channel, Chunk, DataEnd, Footer, Header, Schema
    from mcap.opcode import Opcode
    kind, size, path = sys.argv[1], int(sys.argv[2]), sys.argv[3]
    zeros = bytes(1 << 24)
    if kind == 'zstd':
        import zstandard
        c = zstandard.ZstdCompressor(level=1).compressobj(size=size)
        data = b''.join(c.compress(zeros) for _ in range(size // len(zeros))) + c.flush()
        declared = size
    elif kind == 'lz4':
        import lz4.frame
        c = lz4.frame.LZ4FrameCompressor()          # begin(): no content size stored
        data = c.begin() + b''.join(c.compress(zeros) for _ in range(size // len(zeros)))
        data += c.flush()
        declared = 1000
    else:                              # a small zstd chunk that only declares a huge size
        import zstandard
        data, declared = zstandard.ZstdCompressor().compress(b'x' * 100), size
    b = RecordBuilder()
    b.write(b'\\x89MCAP0\\r\\n')
    Header(profile='ros2', library='bomb').write(b)
    Schema(id=1, name='geometry_msgs/msg/PoseStamped', encoding='ros2msg', data=b'').write(b)
    Channel(id=1, schema_id=1, topic='/drone/pose', message_encoding='cdr',
            metadata={}).write(b)
    Chunk(compression='zstd' if kind != 'lz4' else 'lz4', data=data, message_start_time=0,
          message_end_time=0, uncompressed_crc=0, uncompressed_size=declared).write(b)
    DataEnd(data_section_crc=0).write(b)
    Footer(summary_start=0, summary_offset_start=0, summary_crc=0).write(b)
    b.write(b'\\x89MCAP0\\r\\n')
    open(path, 'wb').write(b.end())
''')

READ = textwrap.dedent('''
    import sys
    from demo_recorder.loader import BagError, load_demonstration
    try:
        load_demonstration(sys.argv[1])
    except BagError as err:
        print(err)
    # this process's own peak (rusage's would count the forked test runner's)
    hwm = [ln for ln in open('/proc/self/status') if ln.startswith('VmHWM:')][0]
    print('peak', int(hwm.split()[1]) * 1024)
''')


#: The reader's address-space cap (bytes): less than one bomb unpacked.
MEMORY_CAP = 2 * MAX_BAG_BYTES


def _cap_memory():
    import resource

    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_CAP, MEMORY_CAP))


@pytest.mark.parametrize('kind', ['zstd', 'lz4', 'declared'])
def test_decompression_bombs_are_refused_in_bounded_memory(tmp_path, kind):
    path = tmp_path / f'{kind}.mcap'
    subprocess.run([sys.executable, '-c', BOMB, kind, str(BOMB_BYTES), str(path)], check=True,
                   timeout=120)
    assert path.stat().st_size < 4 * 2**20
    proc = subprocess.Popen([sys.executable, '-c', READ, str(path)], stdout=subprocess.PIPE,
                            text=True, env={**ros_env(), 'OPENBLAS_NUM_THREADS': '1'},
                            preexec_fn=_cap_memory)
    out, _ = proc.communicate(timeout=120)
    assert proc.returncode == 0 and 'past the' in out, out
    peak = int(out.split('peak ')[-1])
    assert peak < MAX_BAG_BYTES // 2, peak


def _odometry_bag(path, topic='/mocap/odom', extra_pose_topic=None):
    """A bag of nav_msgs/Odometry poses (a motion-capture driver's), frame map, optionally
    beside a PoseStamped topic."""
    from rosbags.typesys import Stores, get_typestore

    from demo_recorder.bag import BagWriter

    ts = get_typestore(Stores.ROS2_JAZZY)
    T = ts.types
    with BagWriter(path, flush_period_s=None) as bag:
        c = bag.add_topic(topic, 'nav_msgs/msg/Odometry', [])
        for k in range(20):
            t = k * 10**8
            msg = T['nav_msgs/msg/Odometry'](
                header=T['std_msgs/msg/Header'](
                    stamp=T['builtin_interfaces/msg/Time'](sec=t // 10**9, nanosec=t % 10**9),
                    frame_id='map'),
                child_frame_id='base_link',
                pose=T['geometry_msgs/msg/PoseWithCovariance'](
                    pose=T['geometry_msgs/msg/Pose'](
                        position=T['geometry_msgs/msg/Point'](x=3.5, y=1.0 + 0.1 * k, z=1.0),
                        orientation=T['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0,
                                                                      w=1.0)),
                    covariance=np.zeros(36)),
                twist=T['geometry_msgs/msg/TwistWithCovariance'](
                    twist=T['geometry_msgs/msg/Twist'](
                        linear=T['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0),
                        angular=T['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0)),
                    covariance=np.zeros(36)))
            bag.write(c, t + 1, bytes(ts.serialize_cdr(msg, 'nav_msgs/msg/Odometry')))
        if extra_pose_topic:
            p = bag.add_topic(extra_pose_topic, POSE_TYPE, [])
            P = T[POSE_TYPE]
            for k in range(20):
                msg = P(header=T['std_msgs/msg/Header'](
                            stamp=T['builtin_interfaces/msg/Time'](sec=0, nanosec=k),
                            frame_id='map'),
                        pose=T['geometry_msgs/msg/Pose'](
                            position=T['geometry_msgs/msg/Point'](x=2.0, y=1.0 + 0.1 * k, z=1.0),
                            orientation=T['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0,
                                                                          w=1.0)))
                bag.write(p, k + 1, bytes(ts.serialize_cdr(msg, POSE_TYPE)))
    return bag.path


def test_an_odometry_bag_loads_as_its_positions(tmp_path):
    demo = load_demonstration(_odometry_bag(tmp_path / 'odom'))
    assert len(demo) == 19 and np.allclose(demo.states[0, :2], [3.5, 1.0])
    both = _odometry_bag(tmp_path / 'both', extra_pose_topic='/mavros/local_position/pose')
    assert np.allclose(load_demonstration(both).states[0, :2], [2.0, 1.0])   # PoseStamped first
    assert np.allclose(load_demonstration(both, topic='/mocap/odom').states[0, :2], [3.5, 1.0])
