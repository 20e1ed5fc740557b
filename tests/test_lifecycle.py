"""`adapt` as a lifecycle node, driven over its lifecycle services as a launch system would,
against the installed executable: nothing is planned before activate, the PX4 setpoints
stream while active, stop on deactivate and come back on activate; shutdown ends the
process. Without ``lifecycle`` the node reports itself active."""

from __future__ import annotations

import time

import numpy as np
import pytest
from lifecycle_msgs.msg import State, Transition
from lifecycle_msgs.srv import ChangeState, GetState
from test_adapt_ros import DEADLINE, Proc, adapt_cmd, bag, episode  # noqa: F401
from test_px4 import PLACEMENT_ARGS, START, Px4Peer

pytestmark = pytest.mark.ros
NS = '/lc'


def _call(peer, client, request, what):
    assert client.wait_for_service(timeout_sec=DEADLINE), f'{client.srv_name}: no service'
    future = client.call_async(request)
    peer.spin_until(future.done, DEADLINE, what)
    return future.result()


def _state(peer, node) -> int:
    client = peer.node.create_client(GetState, f'{node}/get_state')
    return _call(peer, client, GetState.Request(), 'get_state').current_state.id


def _change(peer, node, transition: int) -> bool:
    client = peer.node.create_client(ChangeState, f'{node}/change_state')
    request = ChangeState.Request(transition=Transition(id=transition))
    return _call(peer, client, request, f'transition {transition}').success


def test_a_managed_adapt_plans_on_activate_and_stops_commanding_on_deactivate(bag):  # noqa: F811
    peer = Px4Peer(START, ns=NS)
    adapt = Proc(adapt_cmd(bag, '--px4', *PLACEMENT_ARGS, '-r', f'__ns:={NS}',
                           '-p', 'lifecycle:=true', '-p', 'pose_timeout_s:=30.0'))
    node = f'{NS}/adapt'
    try:
        adapt.wait_for('unconfigured: waiting for configure', DEADLINE)
        assert _state(peer, node) == State.PRIMARY_STATE_UNCONFIGURED
        assert _change(peer, node, Transition.TRANSITION_CONFIGURE)
        assert _state(peer, node) == State.PRIMARY_STATE_INACTIVE
        t_end = time.monotonic() + 1.5
        peer.spin_until(lambda: time.monotonic() > t_end, 3.0, 'idle 1.5 s')
        assert not peer.setpoints and not peer.paths, 'planned before activate'

        assert _change(peer, node, Transition.TRANSITION_ACTIVATE)
        peer.spin_until(lambda: len(peer.setpoints) >= 20, DEADLINE, '20 setpoints', [adapt])
        assert peer.paths and np.allclose(
            [peer.paths[-1].poses[0].pose.position.x, peer.paths[-1].poses[0].pose.position.y],
            START, atol=1e-4)
        assert 'plan from /lc/drone/pose' not in adapt.output   # PX4's pose, not drone/pose

        assert _change(peer, node, Transition.TRANSITION_DEACTIVATE)
        n_off = len(peer.setpoints)
        t_end = time.monotonic() + 1.5
        peer.spin_until(lambda: time.monotonic() > t_end, 3.0, 'idle 1.5 s')
        assert len(peer.setpoints) - n_off <= 2, 'setpoints went on after deactivate'

        n_back = len(peer.setpoints)
        assert _change(peer, node, Transition.TRANSITION_ACTIVATE)
        peer.spin_until(lambda: len(peer.setpoints) >= n_back + 10, DEADLINE,
                        '10 setpoints after the second activate', [adapt])
        assert adapt.output.count('plan from') == 2

        assert _change(peer, node, Transition.TRANSITION_ACTIVE_SHUTDOWN)
        assert adapt.p.wait(timeout=DEADLINE) == 0, adapt.output
    finally:
        peer.close()
        adapt.kill()
    assert 'deactivated: no plan is sent until activated again' in adapt.output


def test_a_managed_adapt_with_a_bad_bag_stays_unconfigured(tmp_path):
    peer = Px4Peer(START, ns='/lcbad')
    adapt = Proc(adapt_cmd(tmp_path / 'missing', '--ros-args', '-r', '__ns:=/lcbad',
                           '-p', 'lifecycle:=true'))
    try:
        adapt.wait_for('unconfigured: waiting for configure', DEADLINE)
        assert not _change(peer, '/lcbad/adapt', Transition.TRANSITION_CONFIGURE)
        assert _state(peer, '/lcbad/adapt') == State.PRIMARY_STATE_UNCONFIGURED
        assert adapt.p.poll() is None          # still there, for a configure with a fix
    finally:
        peer.close()
        adapt.kill()
    assert 'not configured: ' in adapt.output and 'Traceback' not in adapt.output


def test_an_unmanaged_adapt_reports_itself_active(bag):  # noqa: F811
    peer = Px4Peer(START, ns='/lcun')
    adapt = Proc(adapt_cmd(bag, '--start', '3.5,1.0', '--ros-args', '-r', '__ns:=/lcun'))
    try:
        peer.spin_until(lambda: peer.paths, DEADLINE, '/lcun/planner/path', [adapt])
        assert _state(peer, '/lcun/adapt') == State.PRIMARY_STATE_ACTIVE
    finally:
        peer.close()
        adapt.kill()
