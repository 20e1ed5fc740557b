"""A setpoint stream that never stops while the planner runs: one persistent MAVLink link,
SET_POSITION_TARGET_LOCAL_NED at a fixed rate, the current path point by point and then its
last point held, a new path taking over at the next tick.

    stream = SetpointStream(config)     # micrl_planner.vehicle.mavlink.MavlinkConfig
    stream.start()                      # the link and its HEARTBEAT (MavlinkError), the thread
    stream.follow(points)               # (N, 3) in map; replaces the current path at once
    stream.wait_path(timeout)           # until the current path's last point has been sent
    stream.close()                      # stops the thread, closes the link

PX4 leaves offboard when setpoints stop for COM_OF_LOSS_T and ArduPilot's GUIDED holds the
last one: a re-plan must not open a new link (and wait for a HEARTBEAT) or leave a gap, and
the end of a path must not end the stream. Setpoints are position only (POSITION_ONLY_MASK),
in MAV_FRAME_LOCAL_NED about the autopilot's local origin (micrl_planner.vehicle.geo.map_to_ned
with the configured yaw); time_boot_ms counts from ``start``. ``error``: the MavlinkError that
ended the stream (a lost link), or None; ``times``: time.monotonic() of the last 10,000
setpoints sent; ``heartbeat_age()``: seconds since the autopilot's last HEARTBEAT, read on
the same link.
"""

from __future__ import annotations

import collections
import threading
import time

import numpy as np

from micrl_planner.vehicle.geo import map_to_ned
from micrl_planner.vehicle.mavlink import Link, MavlinkConfig, MavlinkError, send_setpoint


class SetpointStream:
    """The stream of the module docstring."""

    def __init__(self, config: MavlinkConfig):
        self.config = config
        self.period = 1.0 / config.setpoint_rate_hz
        self.error: MavlinkError | None = None
        self.sent = 0
        self.times: collections.deque[float] = collections.deque(maxlen=10_000)
        self._lock = threading.Lock()
        self._ned = np.zeros((0, 3))
        self._k = 0
        self._path_done = threading.Event()
        self._stop = threading.Event()
        self._link: Link | None = None
        self._thread: threading.Thread | None = None
        self._last_heartbeat: float | None = None

    def start(self) -> None:
        """Open the link and wait for the autopilot's HEARTBEAT (MavlinkError), then stream."""
        link = Link(self.config)
        try:
            link.wait_heartbeat()
        except BaseException:
            link.close()
            raise
        self._link = link
        self._last_heartbeat = time.monotonic()
        self._thread = threading.Thread(target=self._run, daemon=True, name='setpoints')
        self._thread.start()

    def follow(self, points) -> None:
        """Stream ``points`` (N, 3) in map from the next tick on; MavlinkError for an empty
        or non-finite path."""
        p = np.asarray(points, dtype=float).reshape(-1, 3)
        if len(p) == 0 or not np.isfinite(p).all():
            raise MavlinkError(f'{self.config.url}: setpoints must be a non-empty finite '
                               '(N, 3) array')
        with self._lock:
            self._ned, self._k = map_to_ned(p, self.config.origin.yaw), 0
            self._path_done.clear()

    @property
    def target(self) -> tuple[int, int]:
        """The autopilot's (system, component), once started."""
        return (self._link.target_system, self._link.target_component) if self._link \
            else (0, 0)

    @property
    def path_length(self) -> int:
        """Points in the current path."""
        return len(self._ned)

    def heartbeat_age(self) -> float | None:
        """Seconds since the autopilot's last HEARTBEAT on the link (None before start)."""
        return None if self._last_heartbeat is None else time.monotonic() - self._last_heartbeat

    def wait_path(self, timeout: float) -> bool:
        """Whether the current path's last point was sent within ``timeout`` seconds."""
        return self._path_done.wait(timeout)

    def _run(self) -> None:
        link, t0 = self._link, time.monotonic()
        tick = 0
        try:
            while not self._stop.is_set():
                with self._lock:
                    point = self._ned[min(self._k, len(self._ned) - 1)] \
                        if len(self._ned) else None
                    if point is not None:
                        self._k += 1
                        if self._k >= len(self._ned):
                            self._path_done.set()
                link.heartbeat()
                while (msg := link.conn.recv_match(type='HEARTBEAT', blocking=False)) is not None:
                    if msg.get_srcSystem() == link.target_system:
                        self._last_heartbeat = time.monotonic()
                if point is not None:
                    send_setpoint(link, int((time.monotonic() - t0) * 1000), point)
                    self.sent += 1
                    self.times.append(time.monotonic())
                tick += 1
                self._stop.wait(max(0.0, t0 + tick * self.period - time.monotonic()))
        except OSError as err:
            self.error = MavlinkError(f'{self.config.url}: link lost while streaming '
                                      f'setpoints ({err.strerror or err})')
            self._path_done.set()

    def close(self) -> None:
        """Stop streaming and close the link (at most a few seconds)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        if self._link is not None:
            self._link.close()
            self._link = None
