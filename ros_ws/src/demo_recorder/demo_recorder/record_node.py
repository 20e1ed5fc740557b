"""`record`: subscribe to topics and write them to a rosbag2/MCAP bag (see demo_recorder.bag).

    record --out BAG [--topics drone/pose arena/markers] [--duration S] [--ros-args ...]
    record --recover DAMAGED_BAG --out BAG      (salvage a torn recording, no ROS)

Topic names are resolved as the node resolves them (its namespace and remappings): the
default, relative drone/pose and arena/markers (drone_sim.interfaces) are /drone/pose and
/arena/markers without a namespace and /uav1/drone/pose, /uav1/arena/markers under
``--ros-args -r __ns:=/uav1``; the bag stores the resolved names (demo_recorder.loader finds
the pose topic under either). An absolute name (/mavros/local_position/pose) is taken as is.

Topics are subscribed as soon as a publisher appears (polled every 0.1 s), with the
publishers' QoS mirrored the way rosbag2 does it (transient-local when every publisher is,
reliable when every publisher is), and messages are stored as the raw CDR bytes received
(no decode/encode). The offered QoS of the publishers is stored with each topic so a latched
topic replays latched. The bag is flushed every ``flush_period`` seconds (default 0.5), so
a recorder killed with SIGKILL loses at most that much. An existing output path is never
overwritten: one line on stderr and exit code 2. A write that fails (a full disk) ends the
recording with one line naming the bag and exit code 2.

Log: 'waiting for publishers' at the start; then, per topic, 'recording TOPIC ...' only once
its subscription exists and has matched a publisher (at the discovery tick after the one that
created it), so what is published after that line is in the bag.

Parameters (override with --ros-args -p name:=value): output, topics, flush_period,
qos_depth, duration (s from the first subscription; 0 = until interrupted).
"""

from __future__ import annotations

import importlib
import sys

import rclpy
import rclpy.logging
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from demo_recorder.bag import BagWriter, WriteError, recover_bag, to_bag_qos
from demo_recorder.msgtypes import learn
from demo_recorder.record_config import RecordConfig
from drone_sim.nodes import run_node


def message_class(msgtype: str):
    """The rclpy message class of 'pkg/msg/Name'."""
    pkg, kind, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{pkg}.{kind}'), name)


def subscription_qos(offered: list[QoSProfile], depth: int) -> QoSProfile:
    """rosbag2's adaptive choice: latched if all publishers latch, reliable if all are."""
    latched = bool(offered) and all(
        p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in offered)
    reliable = bool(offered) and all(
        p.reliability == ReliabilityPolicy.RELIABLE for p in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                    else DurabilityPolicy.VOLATILE))


class Recorder(Node):
    """Thin node: discovered topics → raw CDR → BagWriter."""

    def __init__(self, defaults: RecordConfig | None = None):
        super().__init__('recorder')
        d = defaults or RecordConfig(output='unset')
        self.config = RecordConfig(
            output=self.declare_parameter('output', d.output).value,
            topics=self._resolve(self.declare_parameter('topics', list(d.topics)).value),
            flush_period=float(self.declare_parameter('flush_period', d.flush_period).value),
            qos_depth=int(self.declare_parameter('qos_depth', d.qos_depth).value),
            duration=float(self.declare_parameter('duration', d.duration).value))
        self.bag = BagWriter(self.config.output, flush_period_s=self.config.flush_period).open()
        self.subscriptions_by_topic = {}
        self._announced = set()     # topics whose 'recording' line was logged
        self.connections = {}
        self.counts = {t: 0 for t in self.config.topics}
        self._skipped = set()
        self._start = None          # set at the first subscription; duration counts from it
        self.create_timer(0.1, self._discover)
        self.create_timer(self.config.flush_period, self.bag.flush)
        self.get_logger().info(f'writing {self.config.output}; waiting for publishers of '
                               f'{", ".join(self.config.topics)}')
        self._discover()

    def _resolve(self, topics) -> tuple[str, ...]:
        """The absolute names of ``topics`` under this node's namespace and remappings."""
        out = []
        for topic in topics:
            try:
                out.append(self.resolve_topic_name(topic))
            except RuntimeError:    # rclpy's RCLError: not a valid topic name
                raise ValueError(f'not a topic name: {topic!r}') from None
        return tuple(out)

    def _announce(self) -> None:
        """Log 'recording TOPIC' for each subscription made at an earlier tick that has
        matched a publisher: only from then on is a published message sure to be stored."""
        for topic, sub in self.subscriptions_by_topic.items():
            if topic not in self._announced and sub.get_publisher_count() > 0:
                self._announced.add(topic)
                self.get_logger().info(f'recording {topic} [{self.connections[topic].msgtype}]'
                                       f' to {self.config.output}')

    def _discover(self) -> None:
        if self.config.duration > 0.0 and self._start is not None:
            elapsed = (self.get_clock().now() - self._start).nanoseconds * 1e-9
            if elapsed >= self.config.duration:
                self.get_logger().info(f'duration {self.config.duration} s reached')
                self.context.try_shutdown()
                return
        self._announce()
        types = dict(self.get_topic_names_and_types())
        for topic in self.config.topics:
            if topic in self.subscriptions_by_topic or topic in self._skipped:
                continue
            if topic not in types:
                continue
            msgtype = types[topic][0]
            unknown = learn(msgtype)
            if unknown:
                self.get_logger().error(f'{topic}: type {msgtype} unknown to the bag writer '
                                        f'({unknown}); not recorded')
                self._skipped.add(topic)
                continue
            offered = [i.qos_profile for i in self.get_publishers_info_by_topic(topic)]
            if not offered:
                continue
            qos = subscription_qos(offered, self.config.qos_depth)
            conn = self.bag.add_topic(topic, msgtype, [to_bag_qos(p) for p in offered])
            self.connections[topic] = conn
            if self._start is None:
                self._start = self.get_clock().now()
            self.subscriptions_by_topic[topic] = self.create_subscription(
                message_class(msgtype), topic, self._callback(topic, conn), qos, raw=True)
            self.get_logger().debug(f'subscribed {topic} [{msgtype}] '
                                    f'{qos.durability.name.lower()}')

    def _callback(self, topic, conn):
        clock = self.get_clock()

        def write(data: bytes) -> None:
            self.bag.write(conn, clock.now().nanoseconds, data)
            self.counts[topic] += 1
        return write

    def destroy_node(self) -> None:
        try:
            self.bag.close()    # a no-op after a failed write (WriteError: the writer aborted)
            if not self.bag.failed:
                counts = ', '.join(f'{t} {n}' for t, n in self.counts.items())
                # After a signal the context is gone: log without the node's /rosout publisher.
                rclpy.logging.get_logger('recorder.close').info(
                    f'closed {self.config.output}: {counts}')
        finally:
            super().destroy_node()


def run(ns, ros_args) -> int:
    """Record (or ``--recover``) as the parsed command line ``ns`` says; ``ros_args`` go to
    rclpy. The console script is demo_recorder.record_cli.main, which parses first."""
    if ns.recover:
        try:
            n = recover_bag(ns.recover, ns.out)
        except (FileExistsError, FileNotFoundError, WriteError) as err:
            print(f'record: {err}', file=sys.stderr)
            return 2
        print(f'record: recovered {n} messages from {ns.recover} into {ns.out}')
        return 0
    try:
        defaults = RecordConfig(output=ns.out, topics=tuple(ns.topics), duration=ns.duration,
                                flush_period=ns.flush_period, qos_depth=ns.qos_depth)
    except ValueError as err:
        print(f'record: {err}', file=sys.stderr)
        return 2
    return run_node('record', lambda: Recorder(defaults), ros_args,
                    errors=(FileExistsError, ValueError))
