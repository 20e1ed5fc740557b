"""`adapt`: its pure helpers, and bad input → exit 2 with one line on stderr, no traceback.

The bad-input cases run the INSTALLED executable (what `ros2 run micrl_planner adapt` starts).
"""

from __future__ import annotations

import dataclasses
import pathlib
import pickle
import subprocess
import sys

import numpy as np
import pytest
import torch
from conftest import bad_priors, executable, ros_env

from demo_recorder.bag import write_episode_bag, write_pose_bag
from drone_sim.arena import ARENA, Layout
from drone_sim.cli import split_ros_args
from drone_sim.env import DroneEnv
from drone_sim.expert import demonstrate
from drone_sim.sim_config import SimConfig
from micrl_planner.cli import adapt_config as ad
from micrl_planner.planning import plan

LAYOUT = Layout(goal=(5.0, 10.5), obstacle=(1.0, 4.5))


@pytest.fixture(scope='module')
def bags(tmp_path_factory) -> dict[str, pathlib.Path]:
    """A good expert bag and one bag for each kind of bad input."""
    root = tmp_path_factory.mktemp('adapt-bags')
    with DroneEnv(SimConfig()) as env:
        ep = demonstrate(env, LAYOUT, seed=3)
    good = write_episode_bag(root / 'good', ep)
    out = {'good': good, 'missing': root / 'nope'}
    (root / 'empty_dir').mkdir()
    out['not_a_bag'] = root / 'empty_dir'
    trunc = write_episode_bag(root / 'truncated', ep)
    mcap = next(trunc.glob('*.mcap'))
    data = mcap.read_bytes()
    mcap.write_bytes(data[:len(data) // 2] + b'\x00garbage')
    out['truncated'] = trunc
    t = [k * 10_000_000 for k in range(20)]
    xyz = np.column_stack([np.full(20, 3.5), np.linspace(1.0, 3.0, 20), np.ones(20)])
    # the layout only: no PoseStamped topic (one on any other name would be used, e.g. MAVROS's)
    out['no_poses'] = write_pose_bag(root / 'no_poses', [], np.zeros((0, 3)), layout=LAYOUT)
    bad = xyz.copy()
    bad[5, 0] = np.nan
    out['nan'] = write_pose_bag(root / 'nan', t, bad)
    out['one_pose'] = write_pose_bag(root / 'one_pose', t[:1], xyz[:1])
    return out


def run_adapt(*args, timeout=60) -> subprocess.CompletedProcess:
    return subprocess.run([str(executable('micrl_planner', 'adapt')), *map(str, args)],
                          env=ros_env(), capture_output=True, text=True, timeout=timeout)


def assert_one_line_exit_2(res: subprocess.CompletedProcess, *words: str) -> str:
    err = res.stderr.strip()
    assert res.returncode == 2, (res.returncode, res.stderr)
    assert 'Traceback' not in res.stderr and len(err.splitlines()) == 1, res.stderr
    assert err.startswith('adapt: ')
    for w in words:
        assert w in err, err
    return err


# ----------------------------------------------------------------------------- pure helpers
def test_parse_start_and_its_errors():
    assert ad.parse_start('3.5,1.25') == (3.5, 1.25)
    assert ad.parse_start('') is None
    for bad in ('3.5', 'a,b', '1,2,3', '9,1', '3.5,nan', '0.1,5'):
        with pytest.raises(ad.AdaptError) as err:
            ad.parse_start(bad)
        assert '\n' not in str(err.value)


def test_distance_to_path_is_point_to_polyline():
    path = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [1.0, 2.0, 1.0]])
    assert plan.distance_to_path([0.5, 0.3], path) == pytest.approx(0.3)
    assert plan.distance_to_path([1.4, 1.0], path) == pytest.approx(0.4)
    assert plan.distance_to_path([-3.0, -4.0], path) == pytest.approx(5.0)
    assert plan.distance_to_path([2.0, 2.0], path[:1]) == pytest.approx(np.hypot(2, 2))


def test_goal_region_of_a_markerless_demo_is_the_square_past_the_last_pose(bags):
    from demo_recorder.loader import demonstration_from_poses, load_demonstration

    demo = load_demonstration(bags['good'])
    assert plan.goal_region(demo) is demo.layout
    bare = demonstration_from_poses(np.vstack([demo.states, demo.states[-1]
                                               + ARENA.step * demo.actions[-1]]))
    assert bare.layout is None
    region = plan.goal_region(bare)
    x0, x1, y0, y1 = region.box
    assert x1 - x0 == pytest.approx(ARENA.goal_size) and y1 - y0 == pytest.approx(ARENA.goal_size)
    end = bare.states[-1, :2] + ARENA.step * bare.actions[-1, :2]
    assert region.in_goal(*end) and not region.in_goal(*bare.states[0, :2])


def test_config_checks_its_fields():
    with pytest.raises(ad.AdaptError, match='unknown method'):
        ad.AdaptConfig(bag='b', method='bc')
    with pytest.raises(ad.AdaptError, match='--mavlink udp:1.2.3.4: MAVLink URL must be'):
        ad.AdaptConfig(bag='b', mavlink='udp:1.2.3.4')
    with pytest.raises(ad.AdaptError, match='--origin-lat must lie in'):
        ad.AdaptConfig(bag='b', origin_lat=91.0)
    assert ad.AdaptConfig(bag='b', mavlink='tcp:192.168.1.2:5760').mavlink_config().origin \
        == ad.AdaptConfig(bag='b').origin()
    with pytest.raises(ad.AdaptError, match='pose_timeout_s'):
        ad.AdaptConfig(bag='b', pose_timeout_s=float('nan'))
    assert ad.coerce('once', 'true', False) is True
    assert ad.coerce('budget', 3.0, 0) == 3
    with pytest.raises(ad.AdaptError, match='budget must be int'):
        ad.coerce('budget', 2.5, 0)


def test_config_is_read_once_from_options_then_parameters():
    """Each field a parameter; its default the option given, else AdaptConfig's own; an
    option given on the command line wins over the parameter (a params file, -p)."""
    options = vars(ad.parser().parse_args(['b.mcap', '--start', '1.5,2', '--budget', '3',
                                           '--mavlink-mode', 'setpoints']))
    assert ad.read_config({'bag': 'b.mcap'}) == ad.AdaptConfig(bag='b.mcap')
    asked = {}

    def param(name, default):
        asked[name] = default
        return {'budget': 7.0, 'linger_s': '0.5', 'once': 'true'}.get(name, default)

    cfg = ad.read_config(options, param)
    assert set(asked) == {f.name for f in dataclasses.fields(ad.AdaptConfig)}
    assert asked['start'] == '1.5,2' and asked['budget'] == 3 and asked['seed'] == 0
    assert asked['pose_timeout_s'] == ad.AdaptConfig.pose_timeout_s
    assert (cfg.start, cfg.budget, cfg.linger_s, cfg.once) == ((1.5, 2.0), 3, 0.5, True)
    assert cfg.mavlink_mode == 'setpoints' and cfg.method == ad.AdaptConfig.method
    with pytest.raises(ad.AdaptError, match='linger_s must be float'):
        ad.read_config(options, lambda name, default: 'x' if name == 'linger_s' else default)


def test_core_imports_without_rclpy_or_torch():
    """The config, parsing and error paths of `adapt` load neither rclpy nor torch (the
    method registry they check ``--method`` against included)."""
    code = ('import sys; from micrl_planner.cli import adapt; adapt.parser(); '
            'print(sorted(m for m in ("rclpy", "torch") if m in sys.modules))')
    out = subprocess.run([sys.executable, '-c', code], env=ros_env(), capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0 and out.stdout.strip() == '[]', out.stderr


# ----------------------------------------------------------------------------- bad input
@pytest.mark.parametrize('case, words', [
    ('missing', ['no such file']),
    ('not_a_bag', ['not a bag']),
    ('truncated', ['truncated or corrupt']),
    ('no_poses', ['no pose topic']),
    ('nan', ['NaN']),
    ('one_pose', ['fewer than two poses']),
])
def test_bad_bag_exits_2_with_one_line(bags, case, words):
    res = run_adapt(bags[case], '--once')
    assert_one_line_exit_2(res, str(bags[case]), *words)


@pytest.mark.parametrize('args, words', [
    (['--start', '99,1'], ['--start', 'outside the free arena']),
    (['--start', '2.5,4.9'], ['--start', "into the bag's obstacle"]),
    (['--start', '0.9,4.3'], ['--start', "into the bag's obstacle"]),   # hull, not centre
    (['--budget', '99999999999999999999999'], ['budget must lie in [0, 100000]']),
    (['--method', 'bc'], ['invalid choice']),
    (['--seed', '-1'], ['seed must lie in [0, 4294967295]']),
    (['--seed', str(2**63)], ['seed must lie in [0, 4294967295]']),
    (['--ros-args', '-p', f'seed:={2**40}'], ['seed must lie in [0, 4294967295]']),
    (['--mavlink', '/etc/passwd'], ['/etc/passwd', 'not a serial device']),
    (['--margin', '1.5'], ['margin must lie in [0, 1] m']),
    (['--ros-args', '-p', 'margin:=-0.5'], ["margin must be -1 (the method's)"]),
    (['--mavlink', 'udpout:127.0.0.1'], ['MAVLink URL must be']),
    (['--origin-lat', 'north'], ['origin-lat must be a finite number']),
    (['--origin-lon', '200'], ['--origin-lon must lie in [-180, 180]']),
    (['--ros-args', '-p', 'origin_yaw:=nan'], ['--origin-yaw must be a finite number']),
    (['--ros-args', '-p', 'replan_distance:=abc'], ['replan_distance must be float']),
    (['--ros-args', '-p', 'replan_distance:=-1.0'], ['replan_distance must lie in [0, 20]']),
    (['--ros-args', '-p', 'linger_s:=5'], ['parameter linger_s must be float']),
    (['--ros-args', '-p', 'px4_rate_hz:=1.0'], ['px4_rate_hz must lie in [2, 100]']),
    (['--ros-args', '-p', 'n_headings:=12'], ['n_headings must lie in [8, 16]']),
    (['--budget', '3', '--first-budget', '3'], ['first_budget (3) must be below budget (3)']),
])
def test_bad_options_exit_2_with_one_line(bags, args, words):
    assert_one_line_exit_2(run_adapt(bags['good'], '--once', *args), *words)


@pytest.mark.expensive   # 28 s: make test-all; the margin on plans: tests/test_margin.py
def test_margin_option_reaches_the_plan(bags):
    """--margin replaces the method's validated margin (M-ICRL 0.3 m): the node says which
    margin it plans with, and a wider one publishes another plan."""
    import re

    def plan(*extra):
        res = run_adapt(bags['good'], '--once', '--ros-args', '-p', 'linger_s:=0.0', '--',
                        *extra)
        out = res.stdout + res.stderr
        assert res.returncode == 0, out
        margin = re.search(r'plans ([0-9.]+) m clear', out)
        return float(margin.group(1)), out[out.index('waypoints'):].splitlines()[0]

    default, wide, none = plan(), plan('--margin', '0.8'), plan('--margin', '0')
    assert (default[0], wide[0], none[0]) == (0.3, 0.8, 0.0)
    assert wide[1] != none[1]


def test_no_bag_argument_exits_2():
    assert_one_line_exit_2(run_adapt(), 'no bag given', '-p bag:=BAG')


def test_the_bag_may_be_a_parameter(bags):
    """`-p bag:=…` (a launch file's parameters=) does what the positional argument does."""
    res = run_adapt('--once', '--start', '3.5,1.0', '--ros-args', '-p', f'bag:={bags["good"]}',
                    '-p', 'linger_s:=0.5')
    assert res.returncode == 0, res.stderr


class Evil:
    def __reduce__(self):
        return (print, ('pwned',))


def test_pickled_and_foreign_checkpoints_exit_2(bags, tmp_path):
    from micrl_planner.learning.checkpoint import save_checkpoint

    pickled = tmp_path / 'pickled.pt'
    torch.save({'format': 'micrl-prior', 'format_version': 1, 'metadata': '{}',
                'tensors': {'theta': torch.zeros(3)}, 'x': Evil()}, pickled)
    raw = tmp_path / 'raw.pkl'
    raw.write_bytes(pickle.dumps({'a': 1}))
    foreign = tmp_path / 'foreign.pt'
    save_checkpoint(foreign, {'theta': torch.zeros(3)}, {'method': 'micrl'}, n_headings=8)
    payload = torch.load(foreign, weights_only=True)
    payload['metadata'] = payload['metadata'].replace('"x_max": 7.0', '"x_max": 9.0')
    torch.save(payload, foreign)
    cases = ((pickled, ['refused']), (raw, ['refused']),
             (foreign, ['another arena', 'x_max']),
             (tmp_path / 'absent.pt', ['no such checkpoint']))
    procs = [subprocess.Popen([str(executable('micrl_planner', 'adapt')), str(bags['good']),
                               '--once', '--prior', str(path)], env=ros_env(),
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for path, _ in cases]  # in parallel: each start imports torch
    try:
        outs = [p.communicate(timeout=60) for p in procs]
    finally:
        for p in procs:
            p.kill()
    for (path, words), p, (out, err) in zip(cases, procs, outs, strict=True):
        res = subprocess.CompletedProcess(p.args, p.returncode, out, err)
        msg = assert_one_line_exit_2(res, str(path), *words)
        assert 'pwned' not in out + msg


def test_damaged_priors_exit_2_before_use(bags, tmp_path):
    """Wrong shapes, NaN, 1e30, another heading set, a directory: one line, exit 2."""
    cases = bad_priors(tmp_path)
    procs = [subprocess.Popen([str(executable('micrl_planner', 'adapt')), str(bags['good']),
                               '--once', '--prior', str(path)], env=ros_env(),
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for path, _ in cases]
    try:
        outs = [p.communicate(timeout=90) for p in procs]
    finally:
        for p in procs:
            p.kill()
    for (path, words), p, (out, err) in zip(cases, procs, outs, strict=True):
        assert_one_line_exit_2(subprocess.CompletedProcess(p.args, p.returncode, out, err),
                               str(path), words)


def test_first_contact_along_a_path():
    north = np.column_stack([np.full(36, 2.5), np.linspace(1.0, 4.5, 36), np.ones(36)])
    hit = plan.first_contact(LAYOUT, north)
    assert hit is not None and abs(hit[1] - (4.5 - ARENA.half_hull)) < 0.021
    assert plan.first_contact(None, north) is None
    assert plan.first_contact(LAYOUT, north[:10]) is None          # stops at y = 1.9
    # a diagonal that clips the obstacle's corner between two 0.1 m points is found
    h = ARENA.half_hull
    corner = np.array([[4.0 + h + 0.03, 4.5 - h + 0.05, 1.0], [4.0 + h - 0.05, 4.5 - h - 0.03,
                                                               1.0]])
    assert plan.first_contact(LAYOUT, corner[:1]) is None
    assert plan.first_contact(LAYOUT, corner[1:]) is None
    assert plan.first_contact(LAYOUT, corner) is not None


def test_prior_of_another_method_or_for_icrl_exits_2(bags, tmp_path):
    from micrl_planner.learning.methods import Prior, build_model, default_config

    cfg = default_config()
    theta, omega = build_model(cfg).initial()
    path = Prior('icrl-pre', theta, omega, cfg).save(tmp_path / 'pre.pt')
    assert_one_line_exit_2(run_adapt(bags['good'], '--once', '--prior', path),
                           'prior trained for icrl-pre, not micrl', '--method icrl-pre')
    assert_one_line_exit_2(run_adapt(bags['good'], '--once', '--method', 'icrl', '--prior',
                                     path), 'icrl learns from no prior')


def test_help_shows_defaults_an_example_and_imports_neither_torch_nor_rclpy():
    """`adapt --help`: usage, every option with a help text and its default, an example;
    parsed before rclpy or torch is imported (what keeps it fast: bench/cli_help.py times it).
    """
    res = run_adapt('--help')
    assert res.returncode == 0 and res.stderr == ''
    out = res.stdout
    assert out.startswith('usage: adapt BAG') and 'example:\n  adapt ' in out
    for option, default in [('--method', 'micrl'), ('--mavlink-mode', 'mission'),
                            ('--origin-lat', '47.3977'), ('--origin-lon', '8.5456'),
                            ('--origin-alt', '488'), ('--origin-yaw', '0'), ('--seed', '0')]:
        assert option in out and f'(default: {default}' in ' '.join(out.split()), option
    actions = [a for a in ad.parser()._actions if a.dest != 'help']
    assert all(a.help for a in actions)
    assert all(f.name in ' '.join(out.split()).replace('-', '_') for f in
               dataclasses.fields(ad.AdaptConfig))   # every parameter is named
    probe = ('import sys\nfrom micrl_planner.cli import adapt\ntry:\n    adapt.main(["--help"])\n'
             'except SystemExit as e:\n    assert e.code in (0, None), e.code\n'
             'print(sorted(m for m in ("torch", "rclpy") if m in sys.modules))')
    done = subprocess.run([sys.executable, '-c', probe], env=ros_env(), capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip().splitlines()[-1] == '[]', done.stdout


def test_ros_args_are_split_off_without_rclpy():
    own, ros = split_ros_args(['b', '--once', '--ros-args', '-p', 'x:=1', '--', '--seed',
                                  '3', '--ros-args', '--params-file', 'f.yaml'])
    assert own == ['b', '--once', '--seed', '3']
    assert ros == ['--ros-args', '-p', 'x:=1', '--', '--ros-args', '--params-file', 'f.yaml']


def test_shipped_params_file_holds_parameters_at_their_defaults():
    """Every parameter the shipped file lists is a field at its default (a new one may be
    left out: it keeps its default); today it lists them all."""
    import yaml

    path = pathlib.Path(__file__).parents[1] / 'ros_ws/src/micrl_planner/config/adapt.yaml'
    params = yaml.safe_load(path.read_text())['/**/adapt']['ros__parameters']
    fields = {f.name: f.default for f in dataclasses.fields(ad.AdaptConfig)}
    assert set(params) <= set(fields) - {'bag'}
    assert all(params[k] == ('' if k == 'start' else fields[k]) for k in params), params
    assert len(params) > 20                          # the tunables are there


def test_diagnostic_levels():
    from micrl_planner.cli import adapt_diagnostics as dg

    base = dict(method='micrl', solver_calls=11, adapt_s=0.5, plan='reaches the goal',
                pose_age_s=0.1, pose_timeout_s=2.0, heartbeat_age_s=0.2,
                heartbeat_timeout_s=5.0, sink_failed=False)

    def level(**kw):
        return dg.status(dg.PlannerState(**{**base, **kw}))[:2]

    assert level() == (dg.OK, 'planning')
    assert level(plan='none', pose_age_s=None, heartbeat_age_s=None) == \
        (dg.OK, 'adapted, no plan yet')
    assert level(plan='does not reach the goal')[0] == dg.WARN
    assert level(pose_age_s=3.0) == (dg.WARN, 'no pose for 3.0 s')
    assert level(heartbeat_age_s=6.0) == (dg.ERROR, 'no HEARTBEAT from the autopilot for 6.0 s')
    assert level(sink_failed=True, heartbeat_age_s=6.0)[0] == dg.ERROR
