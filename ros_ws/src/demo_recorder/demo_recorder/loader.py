"""Bag → demonstration: read a pose stream, resample it by arc length at the 0.1 m step.

``load_demonstration(path)`` is what the planner calls on one bag. It accepts a rosbag2
directory, or a bare ``.mcap`` file (or a directory whose ``metadata.yaml`` is missing, e.g.
after a crash: its ``.mcap`` is read directly). Every problem with the input raises
``BagError``, whose text is one line naming the file and the problem.

Resampling (``resample_path``): walking the pose samples p_0 … p_{N-1} in time order, the
next state is the point of the polyline at horizontal distance exactly ``ARENA.step`` from
the previous state (the first crossing of the circle ‖(x, y) − s_k‖ = step, interpolated
linearly between samples, z interpolated alike). On a path made of 0.1 m steps this is its
arc-length resampling at 0.1 m; unlike a running arc-length sum it does not accumulate
sensor noise, so millimetre jitter while hovering adds no states. The heading of state k is
the member of the shared heading set nearest in angle to s_{k+1} − s_k.
"""

from __future__ import annotations

import logging
import math
import pathlib

import numpy as np

from demo_recorder.bag import MARKERS_TOPIC, MARKERS_TYPE, POSE_TOPIC, POSE_TYPE, typestore
from drone_sim.arena import ARENA, DEFAULT_N_HEADINGS, headings, nearest_heading
from drone_sim.episode import Demonstration

log = logging.getLogger(__name__)

_MCAP_MAGIC = b'\x89MCAP0\r\n'
#: A sample this close (m) to a full step counts as one (float round-off of 0.1 m moves).
_TOL = 1e-6


class BagError(Exception):
    """A bag that cannot become a demonstration; str() is one line: '<path>: <problem>'."""

    def __init__(self, path, problem: str):
        self.path = str(path)
        self.problem = ' '.join(str(problem).split())
        super().__init__(f'{self.path}: {self.problem}')


def _storage_path(path: pathlib.Path) -> pathlib.Path:
    """What rosbags' Reader should open: the bag directory, or its .mcap if no metadata."""
    if not path.exists():
        raise BagError(path, 'no such file or directory')
    if path.is_dir():
        if (path / 'metadata.yaml').is_file():
            return path
        mcaps = sorted(path.glob('*.mcap'))
        if len(mcaps) == 1:
            log.warning('%s has no metadata.yaml; reading %s directly', path, mcaps[0].name)
            return mcaps[0]
        raise BagError(path, 'not a bag (no metadata.yaml and no single .mcap file)')
    try:
        with path.open('rb') as f:
            magic = f.read(8)
    except OSError as err:
        raise BagError(path, f'cannot read: {err.strerror}') from None
    if magic != _MCAP_MAGIC:
        raise BagError(path, 'not a bag (neither a rosbag2 directory nor an MCAP file)')
    if path.suffix != '.mcap':
        raise BagError(path, 'MCAP file without the .mcap suffix')
    return path


def read_poses(path, topic: str = POSE_TOPIC):
    """Pose samples of one bag: (t_ns (N,) int64, xyz (N, 3) float, layout or None).

    t_ns are the bag's log times, ascending. layout is decoded from the first message on
    /arena/markers when the bag has that topic. Raises BagError on any problem.
    """
    from rosbags.rosbag2 import Reader

    from drone_sim.arena import LayoutError
    from drone_sim.ros_msgs import markers_layout

    path = pathlib.Path(path)
    store = _storage_path(path)
    ts = typestore()
    times, xyz, layout = [], [], None
    try:
        with Reader(store) as reader:
            conns = [c for c in reader.connections if c.topic == topic]
            if not conns:
                found = sorted({c.topic for c in reader.connections}) or ['none']
                raise BagError(path, f'no pose topic {topic} (topics: {", ".join(found)})')
            wrong = [c.msgtype for c in conns if c.msgtype != POSE_TYPE]
            if wrong:
                raise BagError(path, f'pose topic {topic} has type {wrong[0]}, '
                                     f'expected {POSE_TYPE}')
            marks = [c for c in reader.connections
                     if c.topic == MARKERS_TOPIC and c.msgtype == MARKERS_TYPE]
            for conn, t, data in reader.messages(connections=conns + marks[:1]):
                if conn.topic == topic:
                    p = ts.deserialize_cdr(data, POSE_TYPE).pose.position
                    times.append(t)
                    xyz.append((p.x, p.y, p.z))
                elif layout is None:
                    try:
                        layout = markers_layout(ts.deserialize_cdr(data, MARKERS_TYPE))
                    except LayoutError as err:
                        raise BagError(path, f'bad layout on {MARKERS_TOPIC}: {err}') from None
    except BagError:
        raise
    except FileNotFoundError as err:
        raise BagError(path, f'not a bag ({err})') from None
    except Exception as err:  # rosbags/mcap errors of every kind mean a damaged file
        kind = type(err).__name__
        raise BagError(path, f'truncated or corrupt bag ({kind}: {err})') from None
    return np.asarray(times, dtype=np.int64), np.asarray(xyz, dtype=float).reshape(-1, 3), layout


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
    counts as reaching it, so exact 0.1 m moves map onto their own samples. K ≥ 1.
    """
    xyz = np.asarray(xyz, dtype=float)
    states = [xyz[0].copy()]
    cur = xyz[0].copy()
    a = xyz[0].copy()
    s2 = step * step
    reach2 = (step - _TOL) ** 2
    for b in xyz[1:]:
        while (b[0] - cur[0]) ** 2 + (b[1] - cur[1]) ** 2 >= reach2:
            # |a + u (b - a) - cur|² = step² on the horizontal plane, root in [0, 1].
            d = b[:2] - a[:2]
            f = a[:2] - cur[:2]
            qa = float(d @ d)
            qb = 2.0 * float(f @ d)
            qc = float(f @ f) - s2
            u = (-qb + math.sqrt(max(qb * qb - 4.0 * qa * qc, 0.0))) / (2.0 * qa)
            u = min(max(u, 0.0), 1.0)
            cur = a + u * (b - a)
            states.append(cur.copy())
            a = cur.copy()
        a = b
    return np.asarray(states)


def demonstration_from_poses(xyz: np.ndarray, n_headings: int = DEFAULT_N_HEADINGS,
                             layout=None, source: str = '') -> Demonstration:
    """Resampled states (T, 3) and their nearest shared headings (T, 3), T = K − 1.

    A stream that never moves a full step gives no transition: ValueError.
    """
    h = headings(n_headings)
    s = resample_path(xyz)
    if s.shape[0] < 2:
        raise ValueError(f'the poses never move {ARENA.step} m from the first one')
    idx = [nearest_heading(d, n_headings) for d in np.diff(s, axis=0)]
    return Demonstration(states=s[:-1], actions=h[idx], layout=layout, source=source)


def load_demonstration(path, n_headings: int = DEFAULT_N_HEADINGS,
                       topic: str = POSE_TOPIC) -> Demonstration:
    """One bag → Demonstration(states (T, 3), actions (T, 3), layout | None, source=str(path)).

    Raises BagError (one line naming the file and the problem) for a missing path, a
    non-bag, a truncated or corrupt MCAP, a missing pose topic or one of the wrong type,
    fewer than two poses, NaN poses, or poses outside the arena.
    """
    _, xyz, layout = read_poses(path, topic)
    check_poses(path, xyz)
    try:
        return demonstration_from_poses(xyz, n_headings, layout, source=str(path))
    except ValueError as err:
        raise BagError(path, str(err)) from None
