"""drone_sim.launch_args (what the launch files call) and the launch files' own wiring.

launch and launch_ros are not pip-installable, so the launch files are checked as source:
every one compiles, declares mode, layout and start and hands them to sim_parameters;
adapt_sim shuts the launch down when `adapt` exits and passes the shipped adapt.yaml.
"""

import ast
import math

import numpy as np
import pytest
from conftest import ROOT

from drone_sim.arena import Layout, sample_layout
from drone_sim.launch_args import (
    LaunchArgumentError,
    parse_layout,
    sim_arguments,
    sim_parameters,
)

SIM_LAUNCH = ROOT / 'ros_ws/src/drone_sim/launch/sim.launch.py'
ADAPT_LAUNCH = ROOT / 'ros_ws/src/micrl_planner/launch/adapt_sim.launch.py'
BAG_LAYOUT = Layout(goal=(3.5, 10.5), obstacle=(0.6, 4.4))


def test_explicit_arguments_become_sim_parameters():
    assert sim_parameters('dynamic', ' 3.5, 10.5, 0.6, 4.4 ', '3.4,1.1') == {
        'mode': 'dynamic', 'goal_x': 3.5, 'goal_y': 10.5, 'obstacle_x': 0.6, 'obstacle_y': 4.4,
        'start_x': 3.4, 'start_y': 1.1}


def test_empty_arguments_leave_the_sim_its_own_defaults():
    assert sim_parameters() == {'mode': 'kinematic'}
    assert sim_parameters('kinematic', '', '', BAG_LAYOUT, (3.5, 1.0)) == {
        'mode': 'kinematic', 'goal_x': 3.5, 'goal_y': 10.5, 'obstacle_x': 0.6,
        'obstacle_y': 4.4, 'start_x': 3.5, 'start_y': 1.0}


def test_a_seed_names_the_layout_the_sim_would_sample():
    expect = sample_layout(np.random.default_rng(7))
    assert parse_layout('7') == expect
    p = sim_parameters(layout='7')
    assert (p['goal_x'], p['goal_y'], p['obstacle_x'], p['obstacle_y']) == \
        (*expect.goal, *expect.obstacle)
    assert parse_layout('3.5,10.5,0.6,4.4', default=None) == BAG_LAYOUT


@pytest.mark.parametrize(('kwargs', 'words'), [
    ({'mode': 'fast'}, "mode:='fast': expected one of kinematic, dynamic"),
    ({'layout': '1,2'}, "layout:='1,2': expected 4 finite numbers GX,GY,OX,OY"),
    ({'layout': '3.5,10.5,0.6,nan'}, 'expected 4 finite numbers'),
    ({'layout': '3.5,10.5,0.6,40'}, 'outside the arena'),
    ({'layout': 'three'}, 'expected 4 finite numbers'),
    ({'start': '3,x'}, "start:='3,x': expected 2 finite numbers X,Y"),
    ({'start': '30,1'}, 'lies outside the arena'),
    ({'layout': '3.5,10.5,0.6,4.4', 'start': '1.5,4.9'}, 'in contact with the obstacle'),
    ({'start': '1.5,4.9', 'default_layout': BAG_LAYOUT}, 'in contact with the obstacle'),
])
def test_bad_arguments_are_one_line_naming_the_argument(kwargs, words):
    with pytest.raises(LaunchArgumentError) as err:
        sim_parameters(**kwargs)
    text = str(err.value)
    assert words in text and '\n' not in text
    assert text.split(':=')[0] in ('mode', 'layout', 'start')


def test_parameters_are_plain_floats_the_sim_accepts():
    from drone_sim.sim_node import config_from_params

    p = sim_parameters('dynamic', '3.5,10.5,0.6,4.4', '3.4,1.1')
    assert all(isinstance(v, float) and math.isfinite(v) for k, v in p.items() if k != 'mode')
    cfg = config_from_params(p)
    assert cfg.layout == BAG_LAYOUT and cfg.start == (3.4, 1.1) and cfg.mode == 'dynamic'


def _calls(tree, name):
    return [n for n in ast.walk(tree) if isinstance(n, ast.Call)
            and getattr(n.func, 'id', getattr(n.func, 'attr', None)) == name]


@pytest.mark.parametrize('path', sorted(ROOT.glob('ros_ws/src/*/launch/*.launch.py')),
                         ids=lambda p: p.name)
def test_launch_files_compile(path):
    compile(path.read_text(), str(path), 'exec')


@pytest.mark.parametrize('path', [SIM_LAUNCH, ADAPT_LAUNCH], ids=lambda p: p.name)
def test_launch_files_declare_and_check_mode_layout_start(path):
    tree = ast.parse(path.read_text())
    declared = {c.args[0].value for c in _calls(tree, 'DeclareLaunchArgument')
                if isinstance(c.args[0], ast.Constant)}
    if _calls(tree, 'sim_arguments'):                 # the sim's three, from launch_args
        declared |= {name for name, _, _ in sim_arguments('', '')}
    assert {'mode', 'layout', 'start'} <= declared
    assert _calls(tree, 'sim_parameters')


def test_sim_arguments_are_what_sim_parameters_takes():
    import inspect

    args = sim_arguments('sim.yaml', 'the start distribution')
    params = inspect.signature(sim_parameters).parameters
    assert [n for n, _, _ in args] == ['mode', 'layout', 'start']
    assert all(params[n].default == d for n, d, _ in args)
    assert 'empty: sim.yaml' in args[1][2] and 'dynamic' in args[0][2]


def test_adapt_sim_shuts_down_when_adapt_exits_and_reads_adapt_yaml():
    text = ADAPT_LAUNCH.read_text()
    tree = ast.parse(text)
    (handler,) = _calls(tree, 'OnProcessExit')
    kw = {k.arg: k.value for k in handler.keywords}
    assert ast.unparse(kw['target_action']) == 'adapt'
    assert [ast.unparse(c.func) for c in _calls(kw['on_exit'], 'Shutdown')] == ['Shutdown']
    assert "'micrl_planner'), 'config'" in text and "'adapt.yaml'" in text
    assert (ROOT / 'ros_ws/src/micrl_planner/config/adapt.yaml').is_file()   # installed there


# ------------------------------------------------------------- adapt.launch.py (a real vehicle)
REAL_LAUNCH = ROOT / 'ros_ws/src/micrl_planner/launch/adapt.launch.py'


def test_adapt_launch_declares_what_adapt_node_args_takes_and_shuts_down_with_adapt():
    import inspect

    from micrl_planner.cli.launch_args import adapt_node_args

    tree = ast.parse(REAL_LAUNCH.read_text())
    (table,) = [n.value for n in ast.walk(tree) if isinstance(n, ast.Assign)
                and getattr(n.targets[0], 'id', '') == 'ARGUMENTS']
    names = [e.elts[0].value for e in table.elts]
    assert names == list(inspect.signature(adapt_node_args).parameters)
    (handler,) = _calls(tree, 'OnProcessExit')
    assert ast.unparse({k.arg: k.value for k in handler.keywords}['target_action']) == 'adapt'


def test_adapt_node_args_for_a_mocap_vehicle_px4_and_mavlink():
    from micrl_planner.cli.launch_args import adapt_node_args, ros_args

    a = adapt_node_args('demo', namespace='/uav1/', pose_topic='/mocap/uav1/pose',
                        params_file='my.yaml')
    assert a.namespace == 'uav1' and a.remappings == [('drone/pose', '/mocap/uav1/pose')]
    assert a.parameters == ['my.yaml', {'bag': 'demo', 'method': 'micrl',
                                        'use_sim_time': False, 'px4': False}]
    assert ros_args(a) == ['--ros-args', '-r', '__ns:=/uav1', '-r',
                           'drone/pose:=/mocap/uav1/pose', '--params-file', 'my.yaml',
                           '-p', 'bag:=demo', '-p', 'method:=micrl', '-p', 'use_sim_time:=false',
                           '-p', 'px4:=false']
    assert adapt_node_args('demo', sink='px4', use_sim_time='True').parameters[-1] == {
        'bag': 'demo', 'method': 'micrl', 'use_sim_time': True, 'px4': True}
    m = adapt_node_args('demo', sink='mavlink', mavlink='udpin:0.0.0.0:14550',
                        mavlink_mode='setpoints', prior='p.pt').parameters[-1]
    assert (m['mavlink'], m['mavlink_mode'], m['prior']) == ('udpin:0.0.0.0:14550',
                                                            'setpoints', 'p.pt')


@pytest.mark.parametrize(('kwargs', 'words'), [
    ({'bag': ''}, 'bag:= is required'),
    ({'sink': 'ros'}, "sink:='ros': expected one of path, px4, mavlink"),
    ({'sink': 'mavlink'}, 'sink:=mavlink needs mavlink:=URL'),
    ({'mavlink': 'tcp:127.0.0.1:5760'}, 'only for sink:=mavlink'),
    ({'sink': 'mavlink', 'mavlink': 'x', 'mavlink_mode': 'guided'}, "mavlink_mode:='guided'"),
    ({'sink': 'px4', 'pose_topic': '/p'}, 'pose_topic:= is not for sink:=px4'),
    ({'namespace': 'uav 1'}, "namespace:='uav 1': expected a ROS name"),
    ({'use_sim_time': 'yes'}, "use_sim_time:='yes': expected true or false"),
    ({'method': 'bc'}, "method:='bc': expected one of"),
])
def test_bad_adapt_launch_arguments_are_one_line(kwargs, words):
    from micrl_planner.cli.launch_args import adapt_node_args

    args = {'bag': 'demo', **kwargs}
    with pytest.raises(LaunchArgumentError) as err:
        adapt_node_args(**args)
    assert words in str(err.value) and '\n' not in str(err.value)
