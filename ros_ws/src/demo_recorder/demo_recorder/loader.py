"""Bag → demonstration: read a pose stream, resample it by arc length at the 0.1 m step.

``load_demonstration(path)`` is what the planner calls on one bag. It accepts a rosbag2
directory, or a bare ``.mcap`` file (or a directory whose ``metadata.yaml`` is missing, e.g.
after a crash: its ``.mcap`` is read directly). Every problem with the input raises
``BagError``, whose text is one line naming the file and the problem.

Reading goes through mcap's reader and rosbags' CDR decoder, not rosbags' directory reader:
the latter parses metadata.yaml and every QoS profile with ruamel.yaml, several times slower
per bag (what this reader takes: docs/real-systems.md, "Demonstrations as pilots fly them").

Resampling (``resample_path``): walking the pose samples p_0 … p_{N-1} in time order, the
next state is the point of the polyline at horizontal distance exactly ``ARENA.step`` from
the previous state (the first crossing of the circle ‖(x, y) − s_k‖ = step, interpolated
linearly between samples, z interpolated alike). On a path made of 0.1 m steps this is its
arc-length resampling at 0.1 m; unlike a running arc-length sum it does not accumulate
sensor noise, so millimetre jitter while hovering adds no states. The heading of state k is
the member of the shared heading set nearest in angle to s_{k+1} − s_k.

Preparation (``prepare_demonstration``, the pure functions of ``demo_recorder.clean``): a
flight as a pilot flies it is not the expert's corridor, so before the headings are taken
every pose is put on the flight plane z = ARENA.altitude (the paper fixes z; take-off,
climbs and landing keep their horizontal track), gaps between consecutive poses are bridged
by the straight line up to 1 m and refused beyond, and the resampling erases loops: when a
state comes within one step of a state kept earlier (not its predecessor), the states since
that visit are cut and resampling goes on from it (self-crossings, returns along the same
corridor, overshoots flown back, hovers that drift more than a step and back). What was cut
is kept in a ``Cleaning`` record (``load_prepared``; logged as a warning when a loop was
cut or a gap bridged). A demonstration that cannot be used is a BagError naming why: a gap
over 1 m, the hull in a wall (centre outside ``ARENA.free_bounds()``) or in the bag's
obstacle, fewer than two states left, or, without a layout, a flight that ends so near its
start that its goal square (one step past the last state) holds the start. An expert's
flight (kinematic mode, or dynamic without gusts) is unchanged by all of this
(tests/test_imperfect_demos.py).

Which topic holds the poses (``pose_topic_of``), unless the caller names one: /drone/pose;
else the one topic ending in /drone/pose (a recording under a namespace: /uav1/drone/pose);
else the one geometry_msgs/PoseStamped topic (a real drone's bag, e.g. MAVROS's
/mavros/local_position/pose); else the one nav_msgs/Odometry topic (a motion-capture
driver's, MAVROS's local_position/odom). Several candidates at the first step that has any are an
error naming them. The layout comes from the /arena/markers beside the pose topic
(/uav1/arena/markers for /uav1/drone/pose), else from /arena/markers.
"""

from __future__ import annotations

import logging
import pathlib

import numpy as np
import yaml

from demo_recorder.bag import MARKERS_TOPIC, MARKERS_TYPE, POSE_TOPIC, POSE_TYPE, typestore
from demo_recorder.clean import Cleaning, check_goal_apart, prepare, resample
from demo_recorder.mcap_read import MAX_BAG_BYTES
from drone_sim.arena import ARENA, DEFAULT_N_HEADINGS, headings, nearest_heading
from drone_sim.episode import Demonstration
from drone_sim.errors import MicrlError
from drone_sim.files import InputFileError, check_regular, read_regular
from drone_sim.interfaces import frame_problem

log = logging.getLogger(__name__)

_MCAP_MAGIC = b'\x89MCAP0\r\n'
#: The largest metadata.yaml read (bytes); rosbag2's are a few kB.
MAX_METADATA_BYTES = 2**20
_YAML_LOADER = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)
#: A pose stream may be PoseStamped (the sim, MAVROS's local_position/pose) or Odometry
#: (MAVROS's local_position/odom, most motion-capture drivers); its pose is the position.
ODOMETRY_TYPE = 'nav_msgs/msg/Odometry'
POSE_TYPES = (POSE_TYPE, ODOMETRY_TYPE)


class BagError(MicrlError):
    """A bag that cannot become a demonstration; str() is one line: '<path>: <problem>'."""

    def __init__(self, path, problem: str):
        self.path = str(path)
        self.problem = ' '.join(str(problem).split())
        super().__init__(f'{self.path}: {self.problem}')


def _regular(path: pathlib.Path, where: pathlib.Path, what: str, limit: int) -> None:
    """BagError unless ``path`` is a regular file (not a FIFO, device or folder: reading
    one could block or never end) of at most ``limit`` bytes."""
    try:
        check_regular(path, limit)
    except InputFileError as err:
        raise BagError(where, f'{what} {path.name}: {err}') from None


def _metadata_files(path: pathlib.Path, meta: pathlib.Path) -> list:
    """The relative_file_paths of a bag's metadata.yaml, checked to be one MCAP file."""
    _regular(meta, path, 'metadata', MAX_METADATA_BYTES)
    try:
        info = yaml.load(read_regular(meta, MAX_METADATA_BYTES).decode(), Loader=_YAML_LOADER)
        files = info['rosbag2_bagfile_information']['relative_file_paths']
        storage = info['rosbag2_bagfile_information']['storage_identifier']
    except (InputFileError, UnicodeDecodeError, yaml.YAMLError, KeyError, TypeError,
            RecursionError) as err:
        raise BagError(path, f'unreadable metadata.yaml ({type(err).__name__}: '
                             f'{err})') from None
    if not (isinstance(files, list) and all(isinstance(f, str) for f in files)):
        raise BagError(path, 'unreadable metadata.yaml (relative_file_paths is not a list '
                             'of file names)')
    if storage != 'mcap' or len(files) != 1:
        raise BagError(path, f'not a one-file MCAP bag (storage {storage!r}, '
                             f'{len(files)} files)')
    return files


def _mcap_file(path: pathlib.Path) -> pathlib.Path:
    """The .mcap of a bag: named by the directory's metadata.yaml, its only .mcap, or path;
    a regular file of at most MAX_BAG_BYTES."""
    if not path.exists():
        raise BagError(path, 'no such file or directory')
    if path.is_dir():
        meta = path / 'metadata.yaml'
        if meta.exists():
            files = _metadata_files(path, meta)
            mcap = path / pathlib.PurePath(files[0]).name
            if not mcap.exists():
                raise BagError(path, f'metadata.yaml names {mcap.name}, which is missing')
            _regular(mcap, path, 'bag file', MAX_BAG_BYTES)
            return mcap
        mcaps = sorted(path.glob('*.mcap'))
        if len(mcaps) == 1:
            _regular(mcaps[0], path, 'bag file', MAX_BAG_BYTES)
            log.warning('%s has no metadata.yaml; reading %s directly', path, mcaps[0].name)
            return mcaps[0]
        raise BagError(path, 'not a bag (no metadata.yaml and no single .mcap file)')
    _regular(path, path, 'bag file', MAX_BAG_BYTES)
    try:
        with path.open('rb') as f:
            magic = f.read(8)
    except OSError as err:
        raise BagError(path, f'cannot read: {err.strerror}') from None
    if magic != _MCAP_MAGIC:
        raise BagError(path, 'not a bag (neither a rosbag2 directory nor an MCAP file)')
    return path


def pose_topic_of(types: dict[str, str]) -> str | None:
    """The pose topic among a bag's {topic: type} (module docstring), or None when it has
    none; ValueError naming the candidates when several qualify."""
    if POSE_TOPIC in types:
        return POSE_TOPIC
    rules = (lambda t: t.endswith(POSE_TOPIC),      # '/uav1/drone/pose'
             lambda t: types[t] == POSE_TYPE,
             lambda t: types[t] == ODOMETRY_TYPE)
    for rule in rules:
        found = sorted(t for t in types if rule(t))
        if len(found) > 1:
            raise ValueError(f'several pose topics ({", ".join(found)}): name one')
        if found:
            return found[0]
    return None


def markers_topics_of(pose_topic: str) -> tuple[str, ...]:
    """The layout topics to look for beside ``pose_topic``, in order of preference."""
    if pose_topic.endswith(POSE_TOPIC) and pose_topic != POSE_TOPIC:
        return (pose_topic[:-len(POSE_TOPIC)] + MARKERS_TOPIC, MARKERS_TOPIC)
    return (MARKERS_TOPIC,)


def read_poses(path, topic: str | None = None):
    """Pose samples of one bag: (t_ns (N,) int64, xyz (N, 3) float, layout or None).

    ``topic``: the pose topic; None finds it (module docstring, ``pose_topic_of``).
    t_ns are the bag's log times, ascending. layout is decoded from the first message on
    the markers topic beside the pose topic (``markers_topics_of``) when the bag has it.
    The MCAP is read in one pass with mcap's stream reader, each chunk checked before it is
    opened (``demo_recorder.mcap_read``: at most MAX_BAG_BYTES unpacked in all), and the CDR
    decoded by rosbags' Jazzy type store. The poses must be in frame ``map`` and their header
    stamps must not run backwards in log-time order.
    Raises BagError on any problem.
    """
    from demo_recorder.mcap_read import ChunkBoundError, messages
    from drone_sim.arena import LayoutError
    from drone_sim.ros_msgs import markers_layout

    path = pathlib.Path(path)
    mcap = _mcap_file(path)
    with mcap.open('rb') as f:
        head = f.read(8)
        f.seek(max(0, mcap.stat().st_size - 8))
        tail = f.read(8)
    if head != _MCAP_MAGIC:
        raise BagError(path, f'not a bag ({mcap.name} is not an MCAP file)')
    if tail != _MCAP_MAGIC or mcap.stat().st_size < 16:
        raise BagError(path, f'truncated or corrupt MCAP ({mcap.name} lacks its end magic: '
                             'cut short, or torn by a crash; try `record --recover`)')
    ts = typestore()
    by_topic, marks, types = {}, {}, {}
    try:
        with mcap.open('rb') as f:
            for schema, channel, message in messages(f, MAX_BAG_BYTES):
                msgtype = schema.name if schema is not None else '(no schema)'
                types.setdefault(channel.topic, msgtype)
                if msgtype in POSE_TYPES:
                    by_topic.setdefault(channel.topic, []).append((message.log_time,
                                                                   message.data))
                elif msgtype == MARKERS_TYPE:
                    marks.setdefault(channel.topic, message.data)
        if topic is None:
            try:
                topic = pose_topic_of(types) or POSE_TOPIC
            except ValueError as err:
                raise BagError(path, str(err)) from None
        if topic not in types:
            found = ', '.join(sorted(types)) or 'none'
            raise BagError(path, f'no pose topic {topic} (topics with messages: {found})')
        if types[topic] not in POSE_TYPES:
            raise BagError(path, f'pose topic {topic} has type {types[topic]}, '
                                 f'expected {" or ".join(POSE_TYPES)}')
        poses = sorted(by_topic[topic], key=lambda p: p[0])
        times = [t for t, _ in poses]
        xyz, stamps = [], []
        for k, (_, data) in enumerate(poses):
            msg = ts.deserialize_cdr(data, types[topic])
            wrong_frame = frame_problem(msg.header.frame_id)
            if wrong_frame:
                raise BagError(path, f'pose {k} on {topic} has {wrong_frame} (the arena '
                                     f'frame; docs/real-systems.md says how to convert)')
            p = msg.pose.pose.position if types[topic] == ODOMETRY_TYPE else msg.pose.position
            xyz.append((p.x, p.y, p.z))
            stamps.append(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
        check_stamps(path, topic, stamps)
        layout = None
        where = next((t for t in markers_topics_of(topic) if t in marks), None)
        if where is not None:
            try:
                layout = markers_layout(ts.deserialize_cdr(marks[where], MARKERS_TYPE))
            except LayoutError as err:
                raise BagError(path, f'bad layout on {where}: {err}') from None
    except BagError:
        raise
    except ChunkBoundError as err:
        raise BagError(path, str(err)) from None
    except Exception as err:  # mcap/CDR errors of every kind mean a damaged file
        kind = type(err).__name__
        raise BagError(path, f'truncated or corrupt MCAP ({kind}: {err})') from None
    return np.asarray(times, dtype=np.int64), np.asarray(xyz, dtype=float).reshape(-1, 3), layout


def check_stamps(path, topic: str, stamps) -> None:
    """Raise BagError when the header stamps (ns, in log-time order) run backwards: the
    bag's log times and its poses' own times disagree on the order of the flight. A stream
    with no stamps (all zero) is taken in log-time order."""
    st = np.asarray(stamps, dtype=np.int64)
    if len(st) < 2 or not st.any():
        return
    back = np.diff(st) < 0
    if back.any():
        k = int(np.argmax(back)) + 1
        raise BagError(path, f'pose {k} on {topic} is stamped {(st[k - 1] - st[k]) / 1e9:.3f} s '
                             'before the pose logged ahead of it: its header stamps and the '
                             "bag's log times disagree on the order of the flight")


def check_poses(path, xyz: np.ndarray) -> None:
    """Raise BagError unless xyz (N, 3) holds ≥ 2 finite poses on the arena floor."""
    if xyz.shape[0] < 2:
        raise BagError(path, f'fewer than two poses ({xyz.shape[0]}) on the pose topic')
    bad = ~np.isfinite(xyz).all(axis=1)
    if bad.any():
        raise BagError(path, f'pose {int(np.argmax(bad))} is NaN or infinite')
    out = ~((xyz[:, 0] >= 0.0) & (xyz[:, 0] <= ARENA.x_max)
            & (xyz[:, 1] >= 0.0) & (xyz[:, 1] <= ARENA.y_max))
    if out.any():
        k = int(np.argmax(out))
        raise BagError(path, f'pose {k} at ({xyz[k, 0]:.3f}, {xyz[k, 1]:.3f}) lies outside '
                             f'the {ARENA.x_max:g} x {ARENA.y_max:g} m arena')


def resample_path(xyz: np.ndarray, step: float = ARENA.step) -> np.ndarray:
    """States s_k at horizontal spacing exactly ``step`` along samples xyz (N, 3) → (K, 3).

    s_0 = xyz[0]; s_{k+1} is the first point of the polyline after s_k with
    ‖(x, y) − (x_k, y_k)‖ = step (see module docstring); a sample within 1 µm of a full step
    counts as reaching it, so exact 0.1 m moves map onto their own samples. K ≥ 1. No loop
    is cut (``demo_recorder.clean.resample`` with a loop radius does that).
    """
    return resample(xyz, step)[0]


def prepare_demonstration(t_ns, xyz: np.ndarray, n_headings: int = DEFAULT_N_HEADINGS,
                          layout=None, source: str = '') -> tuple[Demonstration, Cleaning]:
    """Time-ordered poses t_ns (N,), xyz (N, 3) → (Demonstration, what cleaning did).

    ``demo_recorder.clean.prepare`` (z projected to the flight plane, gaps bridged or refused,
    loops cut, hull checked), then the heading of each state: states (T, 3) and their nearest
    shared headings (T, 3), T = K − 1. Without a layout the goal square past the last state
    must leave out the start (``clean.check_goal_apart``). CleaningError (a ValueError, one
    line) for a stream that cannot be used.
    """
    h = headings(n_headings)
    s, record = prepare(t_ns, xyz, layout)
    idx = [nearest_heading(d, n_headings) for d in np.diff(s, axis=0)]
    demo = Demonstration(states=s[:-1], actions=h[idx], layout=layout, source=source)
    if layout is None:
        check_goal_apart(demo.states[0], demo.states[-1] + ARENA.step * demo.actions[-1])
    return demo, record


def demonstration_from_poses(xyz: np.ndarray, n_headings: int = DEFAULT_N_HEADINGS,
                             layout=None, source: str = '') -> Demonstration:
    """The Demonstration of poses xyz (N, 3) in time order (``prepare_demonstration``).

    A stream that never moves a full step gives no transition: ValueError.
    """
    return prepare_demonstration(np.arange(len(xyz)), xyz, n_headings, layout, source)[0]


def demonstration_of_stream(t_ns, xyz, source: str,
                            n_headings: int = DEFAULT_N_HEADINGS) -> Demonstration:
    """The Demonstration of poses sent rather than recorded (a nav_msgs/Path): stamps t_ns
    (N,) (all zero: taken in order), xyz (N, 3), no layout; BagError naming ``source`` for
    what ``load_demonstration`` refuses in a bag's poses (fewer than two, NaN, outside the
    arena, stamps backwards, a stream the cleaning cannot use)."""
    xyz = np.asarray(xyz, dtype=float).reshape(-1, 3)
    t_ns = np.asarray(t_ns, dtype=np.int64).reshape(-1)
    check_poses(source, xyz)
    check_stamps(source, source, t_ns)
    if not t_ns.any():
        t_ns = np.arange(len(xyz), dtype=np.int64)
    try:
        return prepare_demonstration(t_ns, xyz, n_headings, None, source=source)[0]
    except ValueError as err:
        raise BagError(source, str(err)) from None


def load_prepared(path, n_headings: int = DEFAULT_N_HEADINGS,
                  topic: str | None = None) -> tuple[Demonstration, Cleaning]:
    """``load_demonstration``'s demonstration and the record of its cleaning (Cleaning)."""
    t_ns, xyz, layout = read_poses(path, topic)
    check_poses(path, xyz)
    try:
        return prepare_demonstration(t_ns, xyz, n_headings, layout, source=str(path))
    except ValueError as err:
        raise BagError(path, str(err)) from None


def load_demonstration(path, n_headings: int = DEFAULT_N_HEADINGS,
                       topic: str | None = None) -> Demonstration:
    """One bag → Demonstration(states (T, 3), actions (T, 3), layout | None, source=str(path)).

    ``topic``: the pose topic; None finds it (module docstring). The poses are cleaned as
    ``demo_recorder.clean`` says (z on the flight plane, loops cut); a cut loop or a bridged
    gap is logged as a warning (one line: ``Cleaning.summary``), the rest at info level.

    Raises BagError (one line naming the file and the problem) for a missing path, a
    non-bag, a FIFO or other non-regular file, a file or chunks past MAX_BAG_BYTES, a
    truncated or corrupt MCAP, a missing pose topic or one of the wrong type, poses in a
    frame other than ``map`` or stamped backwards, fewer than two poses, NaN poses, poses
    outside the arena, and a demonstration that cannot
    be used (module docstring: a gap over 1 m, a hull in a wall or the known obstacle, a
    flight without a layout that ends where it started).
    """
    demo, record = load_prepared(path, n_headings, topic)
    log.log(logging.WARNING if record.changed else logging.INFO, '%s: %s', path,
            record.summary())
    return demo
