"""Where the arena is on Earth and in a vehicle's local frame, and its frames: map (ENU at
the arena's lower-left floor corner), local ENU/NED about a GeoOrigin or an EKF origin
(LocalPlacement), WGS-84.

- map → local ENU (eq. M1): e = x cos ψ − y sin ψ, n = x sin ψ + y cos ψ, u = z.
- map → a vehicle's local NED (eq. M3, LocalPlacement.to_ned): (n, e, −u) of eq. M1 plus
  the arena corner's place (north, east, down) about the vehicle's EKF origin.
- local ENU → WGS-84 (eq. M2, :func:`enu_to_geodetic`): the tangent-plane offset added to
  the origin's ECEF position and converted back (exact, no flat-Earth approximation).

Pure numpy; no ROS, no MAVLink. docs/design.md ("Vehicle frames") derives both.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from drone_sim.errors import MicrlError

#: WGS-84 semi-major axis (m) and flattening.
WGS84_A = 6378137.0
WGS84_F = 1.0 / 298.257223563
_E2 = WGS84_F * (2.0 - WGS84_F)


class GeoError(MicrlError, ValueError):
    """A GeoOrigin that cannot be: str() is one line naming the field."""


def _check_finite(obj, what: str) -> None:
    """GeoError (one line) unless every field of the dataclass ``obj`` is a finite number."""
    for field in dataclasses.fields(obj):
        v = getattr(obj, field.name)
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise GeoError(f'{what}: {field.name} must be a finite number, got {v!r}')


@dataclasses.dataclass(frozen=True)
class GeoOrigin:
    """Where the arena's map origin (lower-left floor corner) is on Earth (module docstring).

    lat, lon: WGS-84 degrees; alt: metres AMSL of the arena floor; yaw: the arena's x axis,
    degrees counter-clockwise from east. The defaults are ArduPilot SITL's usual home
    (47.3977° N, 8.5456° E, 488 m; Zürich) with x east, y north.
    """

    lat: float = 47.3977
    lon: float = 8.5456
    alt: float = 488.0
    yaw: float = 0.0

    def __post_init__(self):
        _check_finite(self, 'origin')
        if not -89.0 <= self.lat <= 89.0:
            raise GeoError(f'origin: lat must lie in [-89, 89] degrees, got {self.lat:g}')
        if not -180.0 <= self.lon <= 180.0:
            raise GeoError(f'origin: lon must lie in [-180, 180] degrees, got {self.lon:g}')


@dataclasses.dataclass(frozen=True)
class LocalPlacement:
    """Where the arena's map origin lies in a vehicle's local NED frame, the frame about its
    EKF origin (PX4's VehicleOdometry and TrajectorySetpoint, MAVLink's LOCAL_NED): north,
    east, down (m), and yaw, the arena's x axis in degrees counter-clockwise from east (the
    GeoOrigin's). The default: the EKF origin is the arena corner, x east."""

    north: float = 0.0
    east: float = 0.0
    down: float = 0.0
    yaw: float = 0.0

    def __post_init__(self):
        _check_finite(self, 'arena placement')

    @property
    def offset(self) -> np.ndarray:
        return np.array([self.north, self.east, self.down], dtype=float)

    def to_ned(self, points) -> np.ndarray:
        """Map (K, 3) → the vehicle's local NED (K, 3), eq. M3."""
        return map_to_ned(points, self.yaw) + self.offset

    def from_ned(self, ned) -> np.ndarray:
        """The vehicle's local NED (K, 3) → map (K, 3), the inverse of eq. M3."""
        return ned_to_map(np.asarray(ned, dtype=float).reshape(-1, 3) - self.offset, self.yaw)

    def from_enu(self, enu) -> np.ndarray:
        """The vehicle's local ENU (K, 3) about the same origin (MAVROS's local position) →
        map (K, 3)."""
        e = np.asarray(enu, dtype=float).reshape(-1, 3)
        return self.from_ned(np.stack([e[:, 1], e[:, 0], -e[:, 2]], axis=1))

    def yaw_ned(self, heading) -> np.ndarray:
        """A heading in map (rad, counter-clockwise from x) as a NED yaw (rad, clockwise from
        north, in [−π, π))."""
        enu = np.asarray(heading, dtype=float) + math.radians(self.yaw)
        return (math.pi / 2 - enu + math.pi) % (2 * math.pi) - math.pi


def map_to_enu(points, yaw_deg: float = 0.0) -> np.ndarray:
    """Map (K, 3) → local ENU (K, 3) at the origin, eq. M1 (a rotation by yaw about up)."""
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    return np.stack([c * p[:, 0] - s * p[:, 1], s * p[:, 0] + c * p[:, 1], p[:, 2]], axis=1)


def enu_to_map(enu, yaw_deg: float = 0.0) -> np.ndarray:
    """Inverse of eq. M1, (K, 3)."""
    return map_to_enu(enu, -yaw_deg)


def map_to_ned(points, yaw_deg: float = 0.0) -> np.ndarray:
    """Map (K, 3) → local NED (K, 3): (n, e, −u) of eq. M1; yaw 0: (x, y, z) ↦ (y, x, −z)."""
    e = map_to_enu(points, yaw_deg)
    return np.stack([e[:, 1], e[:, 0], -e[:, 2]], axis=1)


def ned_to_map(points, yaw_deg: float = 0.0) -> np.ndarray:
    """Inverse of :func:`map_to_ned`, (K, 3)."""
    q = np.asarray(points, dtype=float).reshape(-1, 3)
    return enu_to_map(np.stack([q[:, 1], q[:, 0], -q[:, 2]], axis=1), yaw_deg)


def geodetic_to_ecef(lat_deg, lon_deg, h) -> np.ndarray:
    """WGS-84 (deg, deg, m ellipsoidal) → ECEF (…, 3) in metres."""
    lat, lon = np.radians(lat_deg), np.radians(lon_deg)
    n = WGS84_A / np.sqrt(1.0 - _E2 * np.sin(lat) ** 2)
    return np.stack([(n + h) * np.cos(lat) * np.cos(lon), (n + h) * np.cos(lat) * np.sin(lon),
                     (n * (1.0 - _E2) + h) * np.sin(lat)], axis=-1)


def ecef_to_geodetic(xyz) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ECEF (…, 3) → WGS-84 (lat deg, lon deg, h m); fixed-point latitude, 8 rounds (< 1e-12°
    near the surface, away from the poles)."""
    q = np.asarray(xyz, dtype=float)
    x, y, z = q[..., 0], q[..., 1], q[..., 2]
    p = np.hypot(x, y)
    lat = np.arctan2(z, p * (1.0 - _E2))
    for _ in range(8):
        n = WGS84_A / np.sqrt(1.0 - _E2 * np.sin(lat) ** 2)
        h = p * np.cos(lat) + z * np.sin(lat) - WGS84_A * np.sqrt(1.0 - _E2 * np.sin(lat) ** 2)
        lat = np.arctan2(z, p * (1.0 - _E2 * n / (n + h)))
    h = p * np.cos(lat) + z * np.sin(lat) - WGS84_A * np.sqrt(1.0 - _E2 * np.sin(lat) ** 2)
    return np.degrees(lat), np.degrees(np.arctan2(y, x)), h


def _enu_basis(origin: GeoOrigin) -> np.ndarray:
    """Rows: the east, north, up unit vectors at the origin in ECEF, (3, 3)."""
    lat, lon = math.radians(origin.lat), math.radians(origin.lon)
    sl, cl, so, co = math.sin(lat), math.cos(lat), math.sin(lon), math.cos(lon)
    return np.array([[-so, co, 0.0], [-sl * co, -sl * so, cl], [cl * co, cl * so, sl]])


def enu_to_geodetic(enu, origin: GeoOrigin) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Local ENU (K, 3) at the origin → WGS-84 (lat deg, lon deg, alt m AMSL), eq. M2."""
    e = np.asarray(enu, dtype=float).reshape(-1, 3)
    ecef = geodetic_to_ecef(origin.lat, origin.lon, origin.alt) + e @ _enu_basis(origin)
    return ecef_to_geodetic(ecef)


def geodetic_to_enu(lat_deg, lon_deg, alt, origin: GeoOrigin) -> np.ndarray:
    """Inverse of eq. M2: WGS-84 (K,) × 3 → local ENU (K, 3) at the origin."""
    ecef = geodetic_to_ecef(np.asarray(lat_deg, float), np.asarray(lon_deg, float),
                            np.asarray(alt, float)).reshape(-1, 3)
    return (ecef - geodetic_to_ecef(origin.lat, origin.lon, origin.alt)) @ _enu_basis(origin).T


def map_to_global(points, origin: GeoOrigin) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Map (K, 3) → (lat deg, lon deg, height above the origin m), eqs. M1 + M2."""
    lat, lon, alt = enu_to_geodetic(map_to_enu(points, origin.yaw), origin)
    return lat, lon, alt - origin.alt


def global_to_map(lat_deg, lon_deg, rel_alt, origin: GeoOrigin) -> np.ndarray:
    """Inverse of :func:`map_to_global`: (K,) × 3 → map (K, 3)."""
    enu = geodetic_to_enu(lat_deg, lon_deg, np.asarray(rel_alt, float) + origin.alt, origin)
    return enu_to_map(enu, origin.yaw)
