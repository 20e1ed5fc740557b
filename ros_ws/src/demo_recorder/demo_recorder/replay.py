"""`replay`: bags and evaluation results → a Rerun recording (.rrd file or live viewer).

    replay BAG... [--results results.json [--maps maps.npz] [--map-scale log|linear]]
           [--save out.rrd] [--spawn | --serve] [--bind 127.0.0.1] [--port 9876] [--topic T]

Per bag (entity ``bags/<name>``, one 3D view each, up to 8, seen from above behind the start so
the goal pad shows past the obstacle): the flown path as a line strip, the resampled states of
the demonstration as points, the drone (an orange hull) over the ``sim_time`` timeline (the
bag's log times, relative to its first pose or plan message), the plan (nav_msgs/Path on
/planner/path, or on <ns>/planner/path beside a namespaced pose topic) as a line strip at the
time it was published, and, when the bag carries /arena/markers, the arena: goal, obstacle
and walls as boxes. The pose topic is found as demo_recorder.loader finds it unless --topic
names it.

Per ``evaluate`` results file: one top-down 2D view per test layout with its arena, every
method's flights in the method's colour, contacts, the hulls over ``sim_time``, the learned
cost and reward maps on the floor and a legend (demo_recorder.replay_results). The maps come
from --maps, else from plots/maps.npz (or maps.npz) beside results.json, where ``evaluate``
writes them by default; without either the views have no maps. The blueprint (the layout of
the views) is saved in the recording.

Sinks: --save FILE; --spawn starts a Rerun viewer (or uses the one already listening on
--port) and streams to it; --serve hosts a gRPC server that viewers connect to
(``rerun rerun+http://127.0.0.1:9876/proxy``) until Ctrl-C. Both listen on --bind, default
127.0.0.1 (Rerun's own default is every interface, 0.0.0.0): rr.spawn and rr.serve_grpc of
rerun-sdk 0.41 take no bind address, so replay starts the viewer CLI with ``--bind`` itself
and serves through rr.GrpcServerSink(bind_ip=...). `replay` and the viewer it starts run with
Rerun's analytics off: CI set in their environment (Rerun's analytics skip CI machines) and
FORCE_RERUN_ANALYTICS removed. rerun-sdk 0.41 has no variable that turns analytics off; the
documented permanent opt-out is ``rerun analytics disable`` (the user's own setting, which
replay leaves alone). Without --save, --spawn or --serve the recording goes to replay.rrd.

Bad input (a BagError, an unreadable results or maps file, a --port outside [0, 65535], a
--bind that names no address, a --save file that cannot be written or whose folder does not
exist: checked before any sink starts) or a viewer or server that does not start (rerun's
error as a sink starts) → one line on stderr, exit code 2. --bind is resolved
(``socket.getaddrinfo``) and the viewer or server listens on the address it names. --spawn
needs a display (not exercised by the tests).
"""

from __future__ import annotations

import os
import pathlib
import shutil
import socket
import subprocess
import sys
import time

import numpy as np

from demo_recorder.bag import POSE_TOPIC, typestore
from demo_recorder.loader import (
    MAX_BAG_BYTES,
    BagError,
    _mcap_file,
    check_poses,
    demonstration_from_poses,
    pose_topic_of,
    read_poses,
)
from demo_recorder.replay_results import (
    MAP_SCALES,
    default_maps,
    log_results,
    read_maps,
    read_results,
    results_view,
)
from drone_sim import interfaces
from drone_sim.arena import ARENA, Layout, scene
from drone_sim.cli import Parser
from drone_sim.errors import MicrlError, check_output

__all__ = ['arena_boxes', 'log_bag', 'read_plans', 'read_results', 'replay', 'main']

APP_ID = 'micrl_replay'
PLAN_TOPIC = interfaces.absolute(interfaces.PATH_TOPIC)
PLAN_TYPE = interfaces.PATH_TYPE
DRONE_RGBA = (255, 140, 0, 255)
PLAN_RGBA = (230, 60, 230, 255)
MAX_BAG_VIEWS = 8
#: the 3D views' eye: above and behind the start, looking at the arena's centre.
EYE = {'position': (ARENA.x_max / 2, -0.25 * ARENA.y_max, 0.9 * ARENA.y_max),
       'look_target': (ARENA.x_max / 2, ARENA.y_max / 2, 0.0), 'eye_up': (0.0, 0.0, 1.0)}


class ReplayError(MicrlError):
    """A viewer or server that cannot start; str() is one line."""


def arena_boxes(layout: Layout | None) -> dict[str, tuple[np.ndarray, np.ndarray, tuple]]:
    """name → (centres (k, 3), half sizes (k, 3), rgba 0–255): ``arena.scene``'s boxes."""
    out: dict[str, list] = {}
    for box in scene(layout):
        c, h, rgba = out.setdefault(box.name, ([], [], tuple(round(255 * v) for v in box.rgba)))
        c.append(box.centre)
        h.append([v / 2 for v in box.size])
    return {n: (np.array(c), np.array(h), rgba) for n, (c, h, rgba) in out.items()}


def _log_arena(rec, prefix: str, layout: Layout | None) -> None:
    import rerun as rr

    for name, (centres, half, rgba) in arena_boxes(layout).items():
        rec.log(f'{prefix}/arena/{name}',
                rr.Boxes3D(centers=centres, half_sizes=half, colors=[rgba], fill_mode='solid',
                           labels=[name] if name == 'goal' else None), static=True)


def read_plans(path, topic: str | None = None) -> list[tuple[int, np.ndarray]]:
    """Every plan of a bag: [(log time ns, waypoints (K, 3))], in time order; [] if none.

    The plan topic is <ns>/planner/path beside a pose topic <ns>/drone/pose, else
    /planner/path (``topic``: the pose topic, None finds it as read_poses does). Raises
    BagError on a damaged file or message.
    """
    from demo_recorder.mcap_read import messages

    path = pathlib.Path(path)
    ts = typestore()
    found: dict[str, list] = {}
    types: dict[str, str] = {}
    try:
        with _mcap_file(path).open('rb') as f:
            for schema, channel, message in messages(f, MAX_BAG_BYTES):
                types.setdefault(channel.topic, schema.name if schema is not None else '')
                if schema is not None and schema.name == PLAN_TYPE:
                    found.setdefault(channel.topic, []).append((message.log_time, message.data))
        pose = topic or pose_topic_of(types) or POSE_TOPIC
        ns = pose[:-len(POSE_TOPIC)] if pose.endswith(POSE_TOPIC) else ''
        where = next((t for t in (ns + PLAN_TOPIC, PLAN_TOPIC) if t in found), None)
        out = []
        for t, data in sorted(found.get(where, [])):
            msg = ts.deserialize_cdr(data, PLAN_TYPE)
            xyz = [(p.pose.position.x, p.pose.position.y, p.pose.position.z) for p in msg.poses]
            out.append((int(t), np.asarray(xyz, dtype=float).reshape(-1, 3)))
    except BagError:
        raise
    except Exception as err:  # mcap/CDR errors of every kind, as read_poses reports them
        raise BagError(path, f'unreadable plan ({type(err).__name__}: {err})') from None
    return out


def log_bag(rec, path, topic: str | None = None) -> int:
    """Log one bag under bags/<name>; returns the number of poses. Raises BagError."""
    import rerun as rr

    path = pathlib.Path(path)
    t_ns, xyz, layout = read_poses(path, topic)
    check_poses(path, xyz)
    plans = read_plans(path, topic)
    prefix = bag_prefix(path)
    _log_arena(rec, prefix, layout)
    rec.log(f'{prefix}/path', rr.LineStrips3D([xyz], colors=[(60, 120, 230, 255)],
                                              radii=[0.02]), static=True)
    try:
        demo = demonstration_from_poses(xyz)
        rec.log(f'{prefix}/states', rr.Points3D(demo.states, radii=[0.03],
                                                colors=[(250, 250, 250, 255)]), static=True)
    except ValueError:
        pass  # no full 0.1 m step: nothing to resample
    t0 = min([int(t_ns[0])] + [t for t, _ in plans])
    for t, waypoints in plans:
        rec.set_time('sim_time', duration=(t - t0) * 1e-9)
        rec.log(f'{prefix}/plan', rr.LineStrips3D([waypoints], colors=[PLAN_RGBA], radii=[0.03],
                                                  labels=['plan']))
    # One pose per frame; decimate very long streams to ~20 k frames.
    stride = max(1, len(xyz) // 20000)
    for k in range(0, len(xyz), stride):
        rec.set_time('sim_time', duration=(int(t_ns[k]) - t0) * 1e-9)
        rec.log(f'{prefix}/drone', rr.Boxes3D(centers=[xyz[k]],
                                              half_sizes=[np.array(ARENA.drone_size) / 2],
                                              colors=[DRONE_RGBA], fill_mode='solid'))
    rec.reset_time()
    return len(xyz)


def bag_prefix(path) -> str:
    path = pathlib.Path(path)
    return f'bags/{path.stem if path.is_file() else path.name}'


def blueprint(bags, tasks, info):
    """Bags: one 3D view each (one for all beyond MAX_BAG_VIEWS); results: results_view."""
    import rerun.blueprint as rrb

    parts = []
    if tasks:
        parts.append(results_view(tasks, info))
    if bags:
        prefixes = list(dict.fromkeys(bag_prefix(b) for b in bags))
        if len(prefixes) > MAX_BAG_VIEWS:
            prefixes = ['bags']
        views = [rrb.Spatial3DView(origin=p, name=p.split('/', 1)[-1],
                                   eye_controls=rrb.EyeControls3D(**EYE)) for p in prefixes]
        parts.append(rrb.Grid(*views, name='bags'))
    root = parts[0] if len(parts) == 1 else rrb.Tabs(*parts)
    # The time panel opens collapsed at the end of the flights (drag it to replay them).
    return rrb.Blueprint(root, rrb.TimePanel(timeline='sim_time', state='collapsed',
                                             play_state='following'),
                         rrb.BlueprintPanel(state='collapsed'),
                         rrb.SelectionPanel(state='collapsed'))


def no_analytics_env(env) -> dict:
    """``env`` with Rerun's analytics off (CI set, FORCE_RERUN_ANALYTICS removed)."""
    out = {k: v for k, v in env.items() if k != 'FORCE_RERUN_ANALYTICS'}
    out['CI'] = '1'
    return out


def viewer_env() -> dict:
    """The environment of a viewer replay starts: no analytics, and RERUN_APP_ONLY as
    rr.spawn sets it."""
    return {**no_analytics_env(os.environ), 'RERUN_APP_ONLY': 'true'}


def _listening(host: str, port: int) -> bool:
    with socket.socket(socket.AF_INET6 if ':' in host else socket.AF_INET) as s:
        s.settimeout(0.5)
        return s.connect_ex((host, port)) == 0


def spawn_viewer(bind: str, port: int, timeout_s: float = 30.0) -> str:
    """Start the viewer CLI (``--bind``) unless one listens on ``port``; returns its URL."""
    host = '127.0.0.1' if bind in ('0.0.0.0', '::', '') else bind
    url = f'rerun+http://{host}:{port}/proxy'
    if _listening(host, port):
        return url
    beside = pathlib.Path(sys.executable).with_name('rerun')
    exe = str(beside) if beside.exists() else shutil.which('rerun')
    if exe is None:
        raise ReplayError('no rerun viewer next to this python or on the PATH')
    proc = subprocess.Popen([exe, '--bind', bind, '--port', str(port), '--expect-data-soon'],
                            env=viewer_env(), stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    deadline = time.monotonic() + timeout_s
    while not _listening(host, port):
        if proc.poll() is not None:
            raise ReplayError(f'the rerun viewer exited with code {proc.returncode} '
                              '(no display?)')
        if time.monotonic() > deadline:
            raise ReplayError(f'the rerun viewer did not listen on {host}:{port} within '
                              f'{timeout_s:g} s')
        time.sleep(0.2)
    return url


def resolve_bind(bind: str, port: int) -> str:
    """The numeric address that ``bind`` (a host name or an address) names; ReplayError
    (one line) when it names none."""
    try:
        return socket.getaddrinfo(bind, port, type=socket.SOCK_STREAM)[0][4][0]
    except (OSError, UnicodeError) as err:
        raise ReplayError(f'--bind {bind}: {getattr(err, "strerror", None) or err}') from None


def check_save(save) -> pathlib.Path:
    """``save`` as a path if the recording can be written there, else OutputError or
    ReplayError (one line); a folder that does not exist is refused, not created."""
    path = check_output(save, '--save')
    if not path.absolute().parent.is_dir():
        raise ReplayError(f'--save {path}: folder {path.absolute().parent} does not exist')
    return path


def replay(bags, results=None, save=None, spawn=False, topic: str | None = None,
           maps=None, map_scale: str = 'log', serve=False, bind: str = '127.0.0.1',
           port: int = 9876, on_ready=None) -> dict:
    """Build the recording; returns counts {'bags', 'poses', 'episodes', 'maps', 'url'}.
    With ``serve``, calls ``on_ready(counts)`` and serves until Ctrl-C. Raises BagError or
    ReplayError (or OutputError: ``save`` not writable)."""
    import rerun as rr

    if save:
        check_save(save)
    if spawn or serve:
        bind = resolve_bind(bind, port)
    data = read_results(results) if results else None
    maps = maps or (default_maps(results) if results else None)
    grids, demos = read_maps(maps) if maps and data else ({}, {})
    rec = rr.RecordingStream(APP_ID)
    sinks = []
    try:
        if save:
            sinks.append(rr.FileSink(str(save)))
        if spawn:
            sinks.append(rr.GrpcSink(spawn_viewer(bind, port)))
        if serve:
            server = rr.GrpcServerSink(bind_ip=bind, port=port)
            sinks.append(server)
        rec.set_sinks(*sinks)
    except (RuntimeError, OverflowError) as err:    # rerun's, when a sink cannot start
        first = (str(err).splitlines() or [type(err).__name__])[0]
        raise ReplayError(f"cannot start the recording's sink: {first}") from None
    poses = sum(log_bag(rec, b, topic) for b in bags)
    episodes, tasks, info = log_results(rec, data, grids, demos, map_scale) if data \
        else (0, [], {})
    rec.send_blueprint(blueprint(bags, tasks, info))
    rec.flush()
    counts = {'bags': len(bags), 'poses': poses, 'episodes': episodes,
              'maps': len(info.get('maps', [])), 'url': server.uri if serve else None}
    if on_ready is not None:
        on_ready(counts)
    if serve:
        try:
            while True:
                time.sleep(3600)
        except KeyboardInterrupt:
            pass
    rec.disconnect()
    return counts


def parse_args(argv):
    p = Parser('replay', 'Bags and evaluation results -> a Rerun recording (.rrd file, '
               'viewer or gRPC server):\nper bag the flight, the plan and the arena over '
               "sim_time; per results file every method's\nflights and learned maps.",
               usage='%(prog)s [BAG ...] [--results results.json] [options]',
               example='replay data/paper/test_000/test_000_test --save out/test_000.rrd')
    p.add_argument('bags', nargs='*', metavar='BAG', help='rosbag2 directories or .mcap files')
    p.add_argument('--results', help='results.json written by `evaluate`')
    p.add_argument('--maps', help='maps.npz of `evaluate --plots DIR` (default: '
                                  'plots/maps.npz or maps.npz beside results.json)')
    p.add_argument('--map-scale', default='log', choices=MAP_SCALES,
                   help='colour scale shared by all cost maps')
    p.add_argument('--save', help='write the recording to this .rrd file (default: '
                                  'replay.rrd when neither --spawn nor --serve is given)')
    live = p.add_mutually_exclusive_group()
    live.add_argument('--spawn', action='store_true', help='open a Rerun viewer')
    live.add_argument('--serve', action='store_true',
                      help='host a gRPC server for viewers until Ctrl-C')
    p.add_argument('--bind', default='127.0.0.1',
                   help='address the viewer or server listens on')
    p.add_argument('--port', type=int, default=9876, help='its port, in [0, 65535]')
    p.add_argument('--topic', default=None, help='pose topic (default: found in the bag)')
    ns = p.parse_args(argv)
    if not ns.bags and not ns.results:
        p.error('give at least one BAG or --results')
    if ns.maps and not ns.results:
        p.error('--maps needs --results')
    if not 0 <= ns.port <= 65535:
        p.error(f'--port must lie in [0, 65535], got {ns.port}')
    if not ns.save and not ns.spawn and not ns.serve:
        ns.save = 'replay.rrd'
    return ns


def main(argv=None) -> int:
    ns = parse_args(sys.argv[1:] if argv is None else argv)
    # rerun-sdk's own bindings hold the analytics pipeline too: off before rerun is imported.
    os.environ.pop('FORCE_RERUN_ANALYTICS', None)
    os.environ['CI'] = '1'

    def summary(counts):
        where = [w for w in (ns.save, ns.spawn and 'the viewer', counts['url']) if w]
        print(f'replay: {counts["bags"]} bags ({counts["poses"]} poses), {counts["episodes"]} '
              f'episodes, {counts["maps"]} maps → {", ".join(where)}', flush=True)
        if counts['url']:
            print(f'replay: serving on {counts["url"]} until Ctrl-C', flush=True)

    try:
        replay(ns.bags, ns.results, ns.save, ns.spawn, ns.topic, ns.maps, ns.map_scale,
               ns.serve, ns.bind, ns.port, on_ready=summary)
    except MicrlError as err:
        print(f'replay: {err}', file=sys.stderr)
        return 2
    return 0


if __name__ == '__main__':
    sys.exit(main())
