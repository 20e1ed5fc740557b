"""Setpoint streams that never stop while the planner runs: a path point by point at a fixed
rate on a thread of its own, then its last point held, a new path taking over at the next
tick. ``PathStream`` is the schedule; its subclasses send each point: ``SetpointStream`` as
MAVLink on one persistent link, micrl_planner.vehicle.px4.Px4Stream as PX4 offboard topics.

    stream = SetpointStream(config)     # micrl_planner.vehicle.mavlink.MavlinkConfig
    stream.start()                      # the link, its HEARTBEAT and origin (MavlinkError), the
                                        # thread
    stream.follow(points)               # (N, 3) in map; replaces the current path at once
    stream.wait_path(timeout)           # until the current path's last point has been sent
    stream.close()                      # stops the thread, closes the link

PX4 leaves offboard when setpoints stop for COM_OF_LOSS_T and ArduPilot's GUIDED holds the
last one: a re-plan must not open a new link (and wait for a HEARTBEAT) or leave a gap, and
the end of a path must not end the stream. Points are sent in the vehicle's local NED
(micrl_planner.vehicle.geo.LocalPlacement.to_ned; for MAVLink, the arena corner's place about
the vehicle's EKF origin is read from it where it reports one:
micrl_planner.vehicle.commands.agree_origin), each with the NED yaw of its path's
direction there (the last point keeps the one before; a path of one point: NaN). MAVLink
setpoints are position only (POSITION_ONLY_MASK) in MAV_FRAME_LOCAL_NED; time_boot_ms counts
from ``start``. ``error``: the error that ended the stream (a lost link), or None; ``times``:
time.monotonic() of the last 10,000 setpoints sent; ``heartbeat_age()``: seconds since the
autopilot's last HEARTBEAT, read on the same link (None where the stream has no link).
"""

from __future__ import annotations

import collections
import threading
import time

import numpy as np

from micrl_planner.vehicle.commands import agree_origin
from micrl_planner.vehicle.geo import LocalPlacement
from micrl_planner.vehicle.mavlink import Link, MavlinkConfig, MavlinkError, send_setpoint


def path_yaws(points: np.ndarray, placement: LocalPlacement) -> np.ndarray:
    """The NED yaw (N,) at each point of a map path (N, 3): the direction to the next point,
    the last point the one before's; NaN for a single point."""
    d = np.diff(np.asarray(points, dtype=float)[:, :2], axis=0)
    if len(d) == 0:
        return np.full(len(points), np.nan)
    yaws = placement.yaw_ned(np.arctan2(d[:, 1], d[:, 0]))
    return np.append(yaws, yaws[-1])


class PathStream:
    """The schedule of the module docstring: ``tick`` (a subclass's) sends one point."""

    #: the errors of ``tick`` that end the stream (a lost link), turned into ``error``
    lost_errors: tuple[type[BaseException], ...] = ()

    def __init__(self, rate_hz: float, placement: LocalPlacement, name: str):
        self.name = name
        self.period = 1.0 / rate_hz
        self.placement = placement
        self.error: Exception | None = None
        self.sent = 0
        self.times: collections.deque[float] = collections.deque(maxlen=10_000)
        self._lock = threading.Lock()
        self._ned = np.zeros((0, 3))
        self._yaw = np.zeros(0)
        self._k = 0
        self._path_done = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def tick(self, time_ms: int, ned: np.ndarray | None, yaw: float) -> None:
        """Send the point ``ned`` (3,) with ``yaw`` (None: no path yet); runs on the thread."""
        raise NotImplementedError

    def lost(self, err: BaseException) -> Exception:
        """The error to report for ``err``, one of ``lost_errors``."""
        return err if isinstance(err, Exception) else RuntimeError(str(err))

    def start_thread(self) -> None:
        self._thread = threading.Thread(target=self._run, daemon=True, name=self.name)
        self._thread.start()

    def follow(self, points) -> None:
        """Stream ``points`` (N, 3) in map from the next tick on; ValueError for an empty or
        non-finite path."""
        p = np.asarray(points, dtype=float).reshape(-1, 3)
        if len(p) == 0 or not np.isfinite(p).all():
            raise ValueError(f'{self.name}: setpoints must be a non-empty finite (N, 3) array')
        ned, yaw = self.placement.to_ned(p), path_yaws(p, self.placement)
        with self._lock:
            self._ned, self._yaw, self._k = ned, yaw, 0
            self._path_done.clear()

    @property
    def path_length(self) -> int:
        """Points in the current path."""
        return len(self._ned)

    def wait_path(self, timeout: float) -> bool:
        """Whether the current path's last point was sent within ``timeout`` seconds."""
        return self._path_done.wait(timeout)

    def _run(self) -> None:
        t0 = time.monotonic()
        tick = 0
        try:
            while not self._stop.is_set():
                with self._lock:
                    k = min(self._k, len(self._ned) - 1)
                    point, yaw = (self._ned[k], float(self._yaw[k])) if k >= 0 else (None, 0.0)
                    if point is not None:
                        self._k += 1
                        if self._k >= len(self._ned):
                            self._path_done.set()
                self.tick(int((time.monotonic() - t0) * 1000), point, yaw)
                if point is not None:
                    self.sent += 1
                    self.times.append(time.monotonic())
                tick += 1
                self._stop.wait(max(0.0, t0 + tick * self.period - time.monotonic()))
        except self.lost_errors as err:
            self.error = self.lost(err)
            self._path_done.set()

    def close(self) -> None:
        """Stop streaming (at most a few seconds)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None


class SetpointStream(PathStream):
    """The MAVLink stream of the module docstring, on one persistent link."""

    lost_errors = (OSError,)

    def __init__(self, config: MavlinkConfig):
        super().__init__(config.setpoint_rate_hz, config.placement(), 'setpoints')
        self.config = config
        self._link: Link | None = None
        self._last_heartbeat: float | None = None
        self.origin_note = ''

    def start(self) -> None:
        """Open the link and wait for the autopilot's HEARTBEAT (MavlinkError), then stream."""
        link = Link(self.config)
        try:
            link.wait_heartbeat()
            offset, self.origin_note = agree_origin(link)
        except BaseException:
            link.close()
            raise
        if offset is not None:
            self.placement = LocalPlacement(*offset, yaw=self.config.origin.yaw)
        self._link = link
        self._last_heartbeat = time.monotonic()
        self.start_thread()

    def follow(self, points) -> None:
        """PathStream.follow; MavlinkError for an empty or non-finite path."""
        try:
            super().follow(points)
        except ValueError:
            raise MavlinkError(f'{self.config.url}: setpoints must be a non-empty finite '
                               '(N, 3) array') from None

    @property
    def target(self) -> tuple[int, int]:
        """The autopilot's (system, component), once started."""
        return (self._link.target_system, self._link.target_component) if self._link \
            else (0, 0)

    def heartbeat_age(self) -> float | None:
        """Seconds since the autopilot's last HEARTBEAT on the link (None before start)."""
        return None if self._last_heartbeat is None else time.monotonic() - self._last_heartbeat

    def tick(self, time_ms: int, ned, yaw: float) -> None:
        link = self._link
        link.heartbeat()
        while (msg := link.conn.recv_match(type='HEARTBEAT', blocking=False)) is not None:
            if msg.get_srcSystem() == link.target_system:
                self._last_heartbeat = time.monotonic()
        if ned is not None:
            send_setpoint(link, time_ms, ned)

    def lost(self, err: BaseException) -> Exception:
        return MavlinkError(f'{self.config.url}: link lost while streaming setpoints '
                            f'({getattr(err, "strerror", None) or err})')

    def close(self) -> None:
        """Stop streaming and close the link (at most a few seconds)."""
        super().close()
        if self._link is not None:
            self._link.close()
            self._link = None
