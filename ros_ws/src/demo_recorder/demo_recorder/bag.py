"""rosbag2/MCAP bags: a crash-tolerant streaming writer and the episode → bag writer.

A bag is a rosbag2 directory (version 9) holding ``metadata.yaml`` and ``<name>.mcap``,
storage ``mcap``, ``cdr`` messages with ``ros2msg`` schemas and the offered QoS of every
topic in both the metadata and the MCAP channel metadata, so latched topics replay latched;
each channel also carries its type's RIHS01 ``topic_type_hash`` and metadata.yaml says
``ros_distro: jazzy``, as rosbag2 on Jazzy writes them.
The bytes are produced by rosbags' rosbag2 ``Writer`` (a maintained writer, not a hand-made
format); this module only adds periodic durability on top of it:

``BagWriter.flush()`` closes the pending MCAP chunk, appends a provisional
``DataEnd`` + ``Footer`` (summary offset 0, i.e. "no summary, scan the data section") + magic
and rewrites ``metadata.yaml`` atomically. The next chunk overwrites the provisional tail.
So a recorder killed with SIGKILL between flushes leaves a directory that rosbags' reader
and mcap's reader both open, holding every message up to the last flush; calling
``flush`` at least once a second bounds the loss to one second of messages. (A kill during
the few microseconds of a flush's own write can still leave a torn tail.)

A failed write (a full disk, a file-size limit, a removed directory) raises ``WriteError``,
one line naming the bag (``BAG: cannot write: No space left on device``), and aborts the
writer: the bag keeps what the last flush made readable (``recover_bag`` salvages the rest).

Topic names in a bag are absolute, as rosbag2 stores them: ``POSE_TOPIC`` here is
'/drone/pose', the relative drone_sim.interfaces name resolved without a namespace (what a
node at the root publishes; a recorder under /uav1 stores '/uav1/drone/pose' instead, and
demo_recorder.loader finds either).

Only rosbags and rclpy's message serializer are used; nothing here starts a node.
"""

from __future__ import annotations

import contextlib
import hashlib
import logging
import os
import pathlib
import time
from collections.abc import Iterable, Sequence
from io import BytesIO

import yaml
from rosbags.interfaces import (
    Connection,
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.metadata import dump_qos_v9
from rosbags.rosbag2.storage_mcap import Channel as McapChannel
from rosbags.rosbag2.storage_mcap import McapWriter, write_channel, write_string
from rosbags.typesys import Stores, get_typestore

from drone_sim import interfaces
from drone_sim.arena import ARENA
from drone_sim.errors import MicrlError
from drone_sim.interfaces import LATCHED, MARKERS_TYPE, POSE_TYPE, STREAM, QosSpec

log = logging.getLogger(__name__)

#: the bag names of the recorded topics: '/drone/pose', '/arena/markers' (module docstring)
POSE_TOPIC = interfaces.absolute(interfaces.POSE_TOPIC)
MARKERS_TOPIC = interfaces.absolute(interfaces.MARKERS_TOPIC)

#: rosbag2 metadata version written (Jazzy reads 9).
BAG_VERSION = 9
#: ``ros_distro`` in metadata.yaml: the distribution whose message definitions and RIHS01
#: type hashes the bags carry (rosbags' Jazzy type store).
ROS_DISTRO = 'jazzy'
#: Sim-time period of one expert step in generated bags: one 0.1 m step per 0.1 s (1 m/s).
STEP_PERIOD_NS = 100_000_000
#: Time of the first message of a generated bag (``write_episode_bag``): a fixed epoch,
#: 2024-01-01T00:00:00Z, so that one seed gives the same bytes on every run and the bag does
#: not start in 1970 (tools that show wall-clock dates show this one). ``record`` stamps
#: with the node's clock instead (real time, or /clock under use_sim_time).
GENERATED_EPOCH_NS = 1_704_067_200 * 1_000_000_000

_MAGIC = b'\x89MCAP0\r\n'
# DataEnd (op 0x0F, crc 0) + Footer (op 0x02, summary_start 0, summary_offset_start 0, crc 0).
_PROVISIONAL_TAIL = (b'\x0f' + (4).to_bytes(8, 'little') + bytes(4)
                     + b'\x02' + (20).to_bytes(8, 'little') + bytes(20) + _MAGIC)
_INFINITE = QosTime(sec=9223372036, nsec=854775807)
_ZERO = QosTime(sec=0, nsec=0)

_TYPESTORE = None


def typestore():
    """rosbags' Jazzy type store (message definitions and RIHS01 hashes), loaded once;
    demo_recorder.msgtypes.learn adds installed types outside it."""
    global _TYPESTORE
    if _TYPESTORE is None:
        _TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
    return _TYPESTORE


def _say_jazzy(metadata_yaml: str) -> str:
    """rosbags' metadata text with ros_distro set to ROS_DISTRO (rosbags writes 'rosbags')."""
    return metadata_yaml.replace('ros_distro: rosbags', f'ros_distro: {ROS_DISTRO}')


class _McapStorage(McapWriter):
    """rosbags' MCAP storage plus what rosbag2 (Jazzy) writes there and rosbags leaves out:
    each channel's ``topic_type_hash`` (the type's RIHS01 hash, beside offered_qos_profiles)
    and ros_distro in the embedded rosbag2 metadata."""

    def add_connection(self, connection: Connection, offered_qos_profiles: str) -> None:
        metadata = BytesIO()
        for key, value in (('offered_qos_profiles', offered_qos_profiles),
                           ('topic_type_hash', connection.digest)):
            write_string(metadata, key)
            write_string(metadata, value)
        self.channels.append(McapChannel(connection.id, connection.msgtype, connection.topic,
                                         connection.ext.serialization_format,
                                         metadata.getvalue()))
        self.channel_stats[connection.id] = 0
        write_channel(self.chunk.bio, self.channels[-1], self.schemas)

    def close(self, version: int, metadata: str) -> None:
        super().close(version, _say_jazzy(metadata))


class _Writer(Writer):
    """rosbags' rosbag2 Writer with _McapStorage and ``ros_distro: jazzy`` in metadata.yaml."""

    STORAGE_PLUGINS = {**Writer.STORAGE_PLUGINS, StoragePlugin.MCAP: _McapStorage}

    def close(self) -> None:
        super().close()
        tmp = self.metapath.with_suffix('.yaml.tmp')
        tmp.write_text(_say_jazzy(self.metapath.read_text('utf8')), 'utf8')
        os.replace(tmp, self.metapath)


def make_qos(depth: int = 100, reliable: bool = True, transient_local: bool = False,
             keep_all: bool = False) -> Qos:
    """A rosbags QoS record (what rosbag2 stores as ``offered_qos_profiles``)."""
    return Qos(history=QosHistory.KEEP_ALL if keep_all else QosHistory.KEEP_LAST,
               depth=int(depth),
               reliability=QosReliability.RELIABLE if reliable else QosReliability.BEST_EFFORT,
               durability=(QosDurability.TRANSIENT_LOCAL if transient_local
                           else QosDurability.VOLATILE),
               deadline=_INFINITE, lifespan=_INFINITE, liveliness=QosLiveliness.AUTOMATIC,
               liveliness_lease_duration=_INFINITE, avoid_ros_namespace_conventions=False)


def _qos_time(duration) -> QosTime:
    ns = int(duration.nanoseconds)
    return QosTime(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)


def to_bag_qos(profile) -> Qos:
    """An rclpy QoSProfile (a publisher's offered QoS, as the recorder sees it) as the rosbags
    Qos record stored in offered_qos_profiles; read by attribute, so this module needs no
    rclpy."""
    return Qos(history=QosHistory[profile.history.name],
               depth=int(profile.depth),
               reliability=QosReliability[profile.reliability.name],
               durability=QosDurability[profile.durability.name],
               deadline=_qos_time(profile.deadline), lifespan=_qos_time(profile.lifespan),
               liveliness=QosLiveliness[profile.liveliness.name],
               liveliness_lease_duration=_qos_time(profile.liveliness_lease_duration),
               avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions))


def offered_qos(spec: QosSpec) -> Qos:
    """The record rosbag2 stores for a publisher offering ``spec`` (drone_sim.interfaces; its
    durations are the defaults, stored as infinite)."""
    return make_qos(depth=spec.depth, reliable=spec.reliable,
                    transient_local=spec.transient_local)


#: what the sim offers on /drone/pose and /arena/markers (drone_sim.interfaces)
POSE_QOS = offered_qos(STREAM)
LATCHED_QOS = offered_qos(LATCHED)


class WriteError(MicrlError, OSError):
    """Writing a file failed (ENOSPC, EFBIG, EIO, ...); str() is one line naming the path."""


def write_error(path, err: OSError) -> WriteError:
    """The WriteError of ``err``, raised while writing ``path``: ``PATH: cannot write: why``."""
    if isinstance(err, WriteError):
        return err
    return WriteError(f'{path}: cannot write: {err.strerror or err}')


class BagWriter:
    """Streaming rosbag2 (v9, MCAP) writer that survives SIGKILL up to its last flush.

    Use as a context manager. ``path`` must not exist (never overwrites: rosbags raises
    ``WriterError``, re-raised as ``FileExistsError``). ``flush_period_s``: ``write`` calls
    ``flush`` itself once that much wall time has passed since the last one (None: only
    explicit flushes, as the deterministic dataset writer wants).
    """

    def __init__(self, path, flush_period_s: float | None = 1.0,
                 custom_data: dict[str, str] | None = None):
        self.path = pathlib.Path(path)
        if self.path.exists() or self.path.is_symlink():
            raise FileExistsError(f'{self.path}: exists already, not overwriting')
        self.flush_period_s = flush_period_s
        self._failed = False
        self._writer = _Writer(self.path, version=BAG_VERSION,
                               storage_plugin=StoragePlugin.MCAP)
        for key, value in (custom_data or {}).items():
            self._writer.set_custom_data(key, str(value))
        self._last_flush = time.monotonic()
        self._dirty = False
        self.count = 0

    @property
    def failed(self) -> bool:
        """True after a write raised WriteError (the writer is aborted)."""
        return self._failed

    @property
    def mcap_path(self) -> pathlib.Path:
        return self.path / f'{self.path.name}.mcap'

    @contextlib.contextmanager
    def _writing(self):
        """Turn an OSError of the body into a WriteError naming the bag, aborting the writer
        (its file is closed; later writes raise the same WriteError)."""
        if self._failed:
            raise write_error(self.path, OSError('an earlier write failed'))
        try:
            yield
        except OSError as err:
            self._failed = True
            with contextlib.suppress(Exception):
                self._writer.abort()
            raise write_error(self.path, err) from err

    def open(self) -> BagWriter:
        with self._writing():
            self._writer.open()
        return self

    def add_topic(self, topic: str, msgtype: str, qos: Sequence[Qos] = ()) -> Connection:
        """Register a topic of a type in rosbags' Jazzy store (schema = its ros2msg text)."""
        return self._writer.add_connection(topic, msgtype, typestore=typestore(),
                                           offered_qos_profiles=list(qos))

    def write(self, connection: Connection, t_ns: int, data: bytes) -> None:
        """Append one CDR-serialised message with receive/log time t_ns (ns)."""
        with self._writing():
            self._writer.write(connection, int(t_ns), data)
        self.count += 1
        self._dirty = True
        if (self.flush_period_s is not None
                and time.monotonic() - self._last_flush >= self.flush_period_s):
            self.flush()

    def flush(self) -> None:
        """Make everything written so far readable after a crash (see module docstring)."""
        self._last_flush = time.monotonic()
        storage = self._writer.storage
        if storage is None:
            return
        with self._writing():
            if self._dirty and storage.chunk.msgs:
                storage.close_chunk()
            tail = storage.bio.tell()
            storage.bio.write(_PROVISIONAL_TAIL)
            storage.bio.flush()
            storage.bio.seek(tail)
            self._write_provisional_metadata()
        self._dirty = False

    def _write_provisional_metadata(self) -> None:
        w = self._writer
        count = sum(w.counts.values())
        start = w.min_timestamp if count else 0
        duration = max(0, w.max_timestamp - w.min_timestamp) if count else 0
        name = self.mcap_path.name
        info = {
            'version': w.version, 'storage_identifier': 'mcap', 'relative_file_paths': [name],
            'duration': {'nanoseconds': duration},
            'starting_time': {'nanoseconds_since_epoch': start}, 'message_count': count,
            'topics_with_message_count': [
                {'topic_metadata': {'name': c.topic, 'type': c.msgtype,
                                    'serialization_format': c.ext.serialization_format,
                                    'offered_qos_profiles': dump_qos_v9(
                                        c.ext.offered_qos_profiles),
                                    'type_description_hash': c.digest},
                 'message_count': w.counts[c.id]} for c in w.connections],
            'compression_format': '', 'compression_mode': '',
            'files': [{'path': name, 'starting_time': {'nanoseconds_since_epoch': start},
                       'duration': {'nanoseconds': duration}, 'message_count': count}],
            'custom_data': w.custom_data or None, 'ros_distro': ROS_DISTRO,
        }
        text = yaml.safe_dump({'rosbag2_bagfile_information': info}, default_flow_style=False)
        tmp = self.path / 'metadata.yaml.tmp'
        tmp.write_text(text, 'utf8')
        os.replace(tmp, self.path / 'metadata.yaml')

    def close(self) -> None:
        """Write the MCAP summary and the final metadata.yaml (rosbags' own close)."""
        if self._writer.storage is not None:
            with self._writing():
                self._writer.close()

    def __enter__(self) -> BagWriter:
        return self.open()

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is None:
            self.close()
        else:
            self._writer.abort()
        return False


def canonical_cdr(msg, msgtype: str) -> bytes:
    """CDR bytes of an rclpy message with zeroed padding (deterministic bytes).

    rclpy's serializer leaves alignment padding uninitialised (e.g. inside MarkerArray), so
    the same message can serialise to different bytes; re-encoding through rosbags' CDR
    serializer zeroes it. Decoded content is unchanged.
    """
    from rclpy.serialization import serialize_message

    ts = typestore()
    return bytes(ts.serialize_cdr(ts.deserialize_cdr(serialize_message(msg), msgtype), msgtype))


def write_episode_bag(path, episode, t0_ns: int = GENERATED_EPOCH_NS,
                      period_ns: int = STEP_PERIOD_NS,
                      custom_data: dict[str, str] | None = None) -> pathlib.Path:
    """Write one Episode as a bag: the latched layout markers, then one pose per path point.

    episode.path (T + 1, 3) becomes T + 1 PoseStamped messages on /drone/pose stamped
    t0_ns + k · period_ns (sim time: one 0.1 m step per period, default 0.1 s), preceded by
    the MarkerArray of episode.layout on /arena/markers at t0_ns (default
    GENERATED_EPOCH_NS, a fixed date). Same episode → same bytes (see canonical_cdr).
    Returns the bag directory.
    """
    from drone_sim.ros_msgs import layout_markers, pose_msg

    extra = {'micrl_event': str(episode.event), 'micrl_step_m': repr(ARENA.step)}
    extra.update(custom_data or {})
    with BagWriter(path, flush_period_s=None, custom_data=extra) as bag:
        markers = bag.add_topic(MARKERS_TOPIC, MARKERS_TYPE, [LATCHED_QOS])
        poses = bag.add_topic(POSE_TOPIC, POSE_TYPE, [POSE_QOS])
        bag.write(markers, t0_ns,
                  canonical_cdr(layout_markers(episode.layout, t0_ns), MARKERS_TYPE))
        for k, (x, y, z) in enumerate(episode.path):
            t = t0_ns + k * period_ns
            bag.write(poses, t, canonical_cdr(pose_msg(x, y, z, t), POSE_TYPE))
    return bag.path


def write_pose_bag(path, t_ns: Iterable[int], xyz, layout=None,
                   topic: str = POSE_TOPIC) -> pathlib.Path:
    """Write a bag of PoseStamped samples xyz (N, 3) at times t_ns (N,), plus markers if given.

    The pose stream of a real flight (e.g. Vicon at 100 Hz) has this shape; used by tests and
    benches to build such bags with the same writer as everything else.
    """
    from drone_sim.ros_msgs import layout_markers, pose_msg

    times = [int(t) for t in t_ns]
    with BagWriter(path, flush_period_s=None) as bag:
        if layout is not None:
            markers = bag.add_topic(MARKERS_TOPIC, MARKERS_TYPE, [LATCHED_QOS])
            t0 = times[0] if times else 0
            bag.write(markers, t0, canonical_cdr(layout_markers(layout, t0), MARKERS_TYPE))
        poses = bag.add_topic(topic, POSE_TYPE, [POSE_QOS])
        for t, (x, y, z) in zip(times, xyz, strict=True):
            bag.write(poses, t, canonical_cdr(pose_msg(x, y, z, t), POSE_TYPE))
    return bag.path


def bag_files(path) -> list[pathlib.Path]:
    """The regular files of a bag directory, sorted by name."""
    return sorted(p for p in pathlib.Path(path).iterdir() if p.is_file())


def bag_sha256(path) -> str:
    """SHA-256 (hex) of a bag directory: over each file, sorted by name, as name NUL bytes NUL.

    This is the checksum stored per bag in a dataset manifest. Files are read 1 MiB at a
    time; one over MAX_BAG_BYTES is a ValueError (InputFileError) before it is read.
    """
    from demo_recorder.mcap_read import MAX_BAG_BYTES
    from drone_sim.files import InputFileError, check_regular

    h = hashlib.sha256()
    for f in bag_files(path):
        try:
            check_regular(f, MAX_BAG_BYTES)
        except InputFileError as err:
            raise InputFileError(f'{f.name}: {err}') from None
        h.update(f.name.encode() + b'\0')
        with f.open('rb') as src:
            while block := src.read(2**20):
                h.update(block)
        h.update(b'\0')
    return h.hexdigest()


def recover_bag(src, dst) -> int:
    """Salvage a damaged recording: copy every message in a complete MCAP chunk into bag dst.

    For a .mcap torn mid-write (a kill during a flush, a full disk): mcap's stream reader
    walks the records until the damage; schemas, channels (with their offered QoS) and the
    messages of every whole chunk are rewritten by BagWriter into the new bag dst (which
    must not exist). src is the bag directory or its .mcap. Returns the messages copied.
    """
    from rosbags.rosbag2.metadata import parse_qos

    from demo_recorder.mcap_read import MAX_BAG_BYTES, messages
    from drone_sim.files import InputFileError, check_regular

    src = pathlib.Path(src)
    mcaps = sorted(src.glob('*.mcap')) if src.is_dir() else [src]
    if len(mcaps) != 1 or not mcaps[0].is_file():
        raise FileNotFoundError(f'{src}: no single .mcap file to recover')
    try:
        check_regular(mcaps[0], MAX_BAG_BYTES)
    except InputFileError as err:
        raise FileNotFoundError(f'{mcaps[0]}: {err}') from None
    conns = {}
    copied = 0
    with mcaps[0].open('rb') as f, BagWriter(dst, flush_period_s=None) as out:
        try:
            for schema, ch, rec in messages(f, MAX_BAG_BYTES):
                if ch.id not in conns:
                    qos = parse_qos(ch.metadata.get('offered_qos_profiles', '') or [])
                    conns[ch.id] = out.add_topic(ch.topic, schema.name, qos)
                out.write(conns[ch.id], rec.log_time, rec.data)
                copied += 1
        except Exception as err:  # noqa: BLE001 - the damage itself ends the walk
            log.warning('%s: stopped at damage after %d messages (%s: %s)', mcaps[0], copied,
                        type(err).__name__, err)
    return copied
