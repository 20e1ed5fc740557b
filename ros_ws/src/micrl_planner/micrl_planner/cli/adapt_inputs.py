"""What the `adapt` node adapts to: its bag, its prior, and a demonstration sent as a
nav_msgs/Path; each problem one line (AdaptError).
"""

from __future__ import annotations

import warnings

from drone_sim.interfaces import DEMONSTRATION_TOPIC, frame_problem
from micrl_planner.cli.adapt_config import AdaptConfig
from micrl_planner.learning import methods
from micrl_planner.planning.plan import AdaptError


def load_demo(cfg: AdaptConfig):
    """The bag's Demonstration; AdaptError (one line) for every problem with the bag."""
    from demo_recorder.loader import BagError, load_demonstration

    try:
        return load_demonstration(cfg.bag, n_headings=cfg.n_headings,
                                  topic=cfg.bag_topic or None)
    except BagError as err:
        raise AdaptError(f'adapt: {err}') from None
    except ValueError as err:  # Demonstration's own NaN / shape checks
        raise AdaptError(f'adapt: {cfg.bag}: {" ".join(str(err).split())}') from None


def load_prior(cfg: AdaptConfig):
    """The prior to adapt: ``cfg.prior`` if given, else the method's shipped one (or None).

    AdaptError (one line) for a missing, foreign, pickled or mismatched checkpoint, a prior
    trained by another method, or a prior given to a method that adapts from none ('icrl').
    """
    from micrl_planner.learning.checkpoint import CheckpointError

    uses_prior = methods.get(cfg.method).uses_prior
    try:
        if not cfg.prior:
            return methods.load_default_prior(cfg.method) if uses_prior else None
        if not uses_prior:
            raise AdaptError(f'adapt: {cfg.prior}: method {cfg.method} learns from no prior '
                             f'(methods that adapt one: '
                             f'{", ".join(methods.names(uses_prior=True))})')
        with warnings.catch_warnings():  # torch warns on foreign pickles before refusing
            warnings.simplefilter('ignore')
            prior = methods.load_prior(cfg.prior, n_headings=cfg.n_headings)
    except CheckpointError as err:
        raise AdaptError(f'adapt: {" ".join(str(err).split())}') from None
    if prior.method != cfg.method:
        raise AdaptError(f'adapt: {cfg.prior}: prior trained for {prior.method}, not {cfg.method} '
                         f'(use --method {prior.method})')
    return prior


def demonstration_of_path(msg, n_headings: int):
    """The Demonstration of a nav_msgs/Path (``demo_recorder.loader.demonstration_of_stream``:
    poses in map, in time order; no layout); AdaptError (one line) for a frame other than
    map or any problem that loader finds."""
    from demo_recorder.loader import BagError, demonstration_of_stream

    others = {p.header.frame_id for p in msg.poses} - {'', msg.header.frame_id}
    wrong = frame_problem(msg.header.frame_id) or (
        f'poses in frame {sorted(others)[0]!r} in a path in map' if others else None)
    if wrong is not None:
        raise AdaptError(wrong)
    xyz = [(p.pose.position.x, p.pose.position.y, p.pose.position.z) for p in msg.poses]
    t_ns = [p.header.stamp.sec * 10**9 + p.header.stamp.nanosec for p in msg.poses]
    try:
        return demonstration_of_stream(t_ns, xyz, DEMONSTRATION_TOPIC, n_headings)
    except BagError as err:
        raise AdaptError(err.problem) from None
