"""Recorder throughput: a separate process publishes PoseStamped at 1 kHz, `record` writes them.

    .venv/bin/python bench/recorder.py [--rate 1000] [--seconds 5] [--out DIR]

Starts the installed `record` executable (as `ros2 run demo_recorder record` would) and a
publisher process (reliable, depth 1000, paced by a monotonic clock), stops the recorder with
SIGINT once the publisher is done, then counts the poses in the bag with rosbags. Prints the
achieved publish rate, drops (published − recorded), and bytes per pose.
The publisher stamps message i with header.stamp = i ns so drops and order can be checked.
"""

from __future__ import annotations

import argparse
import os
import pathlib
import signal
import subprocess
import sys
import tempfile
import time

from drone_sim.interfaces import POSE_TOPIC, absolute

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'tests'))


def publish(rate: float, seconds: float, topic: str) -> int:
    """Publisher process body: waits for a subscriber (≤ 20 s), then publishes rate·seconds."""
    import rclpy
    from geometry_msgs.msg import PoseStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from drone_sim.ros_msgs import pose_msg

    rclpy.init()
    node = rclpy.create_node('bench_pose_publisher')
    pub = node.create_publisher(PoseStamped, topic,
                                QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    deadline = time.monotonic() + 20.0
    while pub.get_subscription_count() < 1:
        if time.monotonic() > deadline:
            print('publisher: no subscriber within 20 s', file=sys.stderr)
            return 1
        rclpy.spin_once(node, timeout_sec=0.05)
    time.sleep(0.5)
    n = int(rate * seconds)
    t0 = time.monotonic()
    for i in range(n):
        while time.monotonic() < t0 + i / rate:
            pass
        pub.publish(pose_msg(3.5, 1.0 + 1e-4 * (i % 1000), 1.0, i))
    wall = time.monotonic() - t0
    print(f'published {n} in {wall:.3f} s', flush=True)
    time.sleep(1.0)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--rate', type=float, default=1000.0)
    p.add_argument('--seconds', type=float, default=5.0)
    p.add_argument('--out', default=None, help='bag directory (default: a temporary one)')
    p.add_argument('--publish', action='store_true', help=argparse.SUPPRESS)
    ns = p.parse_args(argv)
    topic = absolute(POSE_TOPIC)   # the name in a bag recorded without a namespace
    if ns.publish:
        return publish(ns.rate, ns.seconds, topic)

    from conftest import executable, ros_env
    from rosbags.rosbag2 import Reader

    from demo_recorder.bag import typestore

    tmp = tempfile.TemporaryDirectory()
    out = pathlib.Path(ns.out) if ns.out else pathlib.Path(tmp.name) / 'bench_bag'
    env = ros_env()
    env.setdefault('ROS_DOMAIN_ID', str(1 + os.getpid() % 200))
    rec = subprocess.Popen([sys.executable, str(executable('demo_recorder', 'record')),
                            '--out', str(out), '--topics', topic], env=env,
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    pub = subprocess.Popen([sys.executable, __file__, '--publish', '--rate', str(ns.rate),
                            '--seconds', str(ns.seconds)], env=env,
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    t_start = time.monotonic()
    try:
        pub_out, _ = pub.communicate(timeout=ns.seconds + 60)
    finally:
        rec.send_signal(signal.SIGINT)
        rec_out = rec.stdout.read()             # until the recorder closes its output
        _, status, usage = os.wait4(rec.pid, 0)
        rec.returncode = os.waitstatus_to_exitcode(status)
    rec_wall = time.monotonic() - t_start
    rec_cpu = usage.ru_utime + usage.ru_stime
    if pub.returncode != 0:
        print(pub_out + rec_out, file=sys.stderr)
        return 1
    published = int(rate_line.split()[1]) if (rate_line := next(
        (ln for ln in pub_out.splitlines() if ln.startswith('published')), None)) else 0
    wall = float(rate_line.split()[3]) if rate_line else float('nan')
    ts = typestore()
    stamps = []
    with Reader(out) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        for _, _, data in reader.messages(connections=conns):
            stamps.append(ts.deserialize_cdr(data, 'geometry_msgs/msg/PoseStamped')
                          .header.stamp.nanosec)
    size = sum(f.stat().st_size for f in out.iterdir())
    recorded = len(stamps)
    in_order = all(a < b for a, b in zip(stamps, stamps[1:], strict=False))
    print(f'recorder bench: target {ns.rate:.0f} Hz for {ns.seconds:g} s')
    print(f'  published {published} poses in {wall:.3f} s = {published / wall:.0f} Hz')
    print(f'  recorded  {recorded} poses, drops {published - recorded}, '
          f'unique {len(set(stamps))}, in order {in_order}')
    print(f'  bag {size} bytes = {size / max(recorded, 1):.1f} bytes/pose (metadata included)')
    print(f'  recorder CPU {rec_cpu:.2f} s over {rec_wall:.1f} s of its life '
          f'(start-up and discovery included), exit {rec.returncode}')
    return 0 if recorded == published else 1


if __name__ == '__main__':
    sys.exit(main())
