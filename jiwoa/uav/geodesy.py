"""WGS-84 geodesy for exporting plans: geodetic <-> ECEF <-> local East-North-Up (NumPy float64).

Frames and units:

* **geodetic** ``(lat, lon, h)``: latitude and longitude in degrees (north and east positive),
  ``h`` the height above the WGS-84 ellipsoid in metres;
* **ECEF** ``(X, Y, Z)`` in metres: origin at the Earth's centre, Z along the polar axis (north),
  X through (0 deg, 0 deg), Y through (0 deg, 90 deg E);
* **local** ``(x, y, z)`` in metres: the East-North-Up (ENU) frame tangent to the ellipsoid at
  a scene's ``origin = [lat, lon, alt]``: ``x`` east, ``y`` north, ``z`` up along the
  ellipsoid normal, the origin at local (0, 0, 0). This is jiwoa's scene frame (scene x = east,
  y = north, z = up: the dynamics read it the same way, :func:`jiwoa.dynamics.reference.
  scene_to_ned` maps it to NED ``(n, e, d) = (y, x, -z)``). The frame is a plane: a point at
  local ``z = 0`` 1 km from the origin is about 8 cm above the ellipsoid (the Earth curves
  away below it); the conversions here are exact, not flat-Earth approximations.

ECEF -> geodetic is Bowring's method (1976) *iterated* to its fixed point: the parametric
latitude ``beta`` is re-estimated from each latitude until the latitude changes by less than
1e-15 rad (2-3 iterations anywhere from the Earth's centre region outwards; at most 10);
the height is ``p cos(lat) + Z sin(lat) - a sqrt(1 - e^2 sin^2 lat)``, valid at the poles too.
Accuracy: below 1e-9 degree in latitude and 1e-6 m in height for heights from -10 km to
100 km (``tests/test_export.py`` checks round trips at 1e-9 deg).

**Vertical datum** (:class:`Datum`). A scene's origin altitude is read, by default, as a height
above mean sea level (``"amsl"``: what a map, a survey or a ground station gives), or as an
ellipsoidal height (``"ellipsoid"``: what a GNSS receiver reports raw). The two differ by the
geoid undulation ``N`` (``h = H + N``; between about -107 and +86 m on Earth, EGM2008), which
jiwoa does not model: a scene may give it (``geoid_undulation``, metres, read off a geoid
model for the origin) and is otherwise missing the one height that needs it. The conversions
above need an ellipsoidal origin: an ``"amsl"`` origin is placed at ``H + N`` (``H`` where N is
not given: the horizontal positions move by at most |N| x distance / Earth radius, 1.7 cm at
1 km for |N| = 107 m, and every height *relative* to the origin is unchanged). Heights above
mean sea level are then ``h - N`` (N taken constant over the scene: it changes by well under
a metre over a few kilometres), ellipsoidal heights ``h``; which of them are known is
:attr:`Datum.amsl_known` and :attr:`Datum.ellipsoidal_known`.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

__all__ = ["WGS84_A", "WGS84_F", "WGS84_B", "WGS84_E2", "check_origin", "geodetic_to_ecef",
           "ecef_to_geodetic", "ecef_to_enu", "enu_to_ecef", "local_to_geodetic",
           "geodetic_to_local", "enu_rotation", "DATUMS", "MAX_UNDULATION", "Datum",
           "check_datum"]

WGS84_A = 6378137.0                   # semi-major axis, m
WGS84_F = 1.0 / 298.257223563         # flattening
WGS84_B = WGS84_A * (1.0 - WGS84_F)   # semi-minor axis, m (6356752.314245...)
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)  # first eccentricity squared
_EP2 = WGS84_E2 / (1.0 - WGS84_E2)    # second eccentricity squared
DATUMS = ("amsl", "ellipsoid")       # what a scene origin's altitude is a height above
MAX_UNDULATION = 120.0               # |N| accepted, metres (the geoid: -107 to +86 m)


class Datum(NamedTuple):
    """The vertical datum of a scene origin's altitude (module docstring).

    kind: ``"amsl"`` (height above mean sea level, the default) or ``"ellipsoid"``;
    undulation: the geoid undulation N at the origin in metres (``h = H + N``), or None when
    not given.
    """

    kind: str = "amsl"
    undulation: float | None = None

    @property
    def _n(self) -> float:
        return 0.0 if self.undulation is None else float(self.undulation)

    @property
    def amsl_known(self) -> bool:
        """Heights above mean sea level are exact (an amsl origin, or N given)."""
        return self.kind == "amsl" or self.undulation is not None

    @property
    def ellipsoidal_known(self) -> bool:
        """Ellipsoidal heights are exact (an ellipsoidal origin, or N given)."""
        return self.kind == "ellipsoid" or self.undulation is not None

    def ellipsoidal_origin(self, origin: Any) -> np.ndarray:
        """The origin with its altitude as the ellipsoidal height the conversions use (an
        amsl origin: ``H + N``, ``H`` when N is not given)."""
        o = check_origin(origin).copy()
        if self.kind == "amsl":
            o[2] += self._n
        return o

    def amsl(self, h: Any) -> np.ndarray:
        """Heights above mean sea level of heights ``h`` computed about
        :meth:`ellipsoidal_origin` (``h - N``); meaningful where :attr:`amsl_known`."""
        return np.asarray(h, dtype=np.float64) - self._n

    def describe(self) -> dict:
        """The datum as written in exports."""
        return {"origin_datum": self.kind, "geoid_undulation": self.undulation,
                "amsl_known": self.amsl_known, "ellipsoidal_known": self.ellipsoidal_known}


def check_datum(kind: Any = "amsl", undulation: Any = None) -> Datum:
    """A :class:`Datum` from its parts, or a ValueError naming the parameter and the accepted
    values (kind in :data:`DATUMS`; undulation None or a finite number of metres within
    +-:data:`MAX_UNDULATION`)."""
    if kind not in DATUMS:
        raise ValueError(f"'origin_datum' must be one of {', '.join(DATUMS)}; got {kind!r}")
    if undulation is not None:
        ok = isinstance(undulation, (int, float)) and not isinstance(undulation, bool)
        if not (ok and math.isfinite(undulation) and abs(undulation) <= MAX_UNDULATION):
            raise ValueError(f"'geoid_undulation' must be a finite number of metres in "
                             f"[-{MAX_UNDULATION:g}, {MAX_UNDULATION:g}]; got {undulation!r}")
        undulation = float(undulation)
    return Datum(str(kind), undulation)


def check_origin(origin: Any, name: str = "origin") -> np.ndarray:
    """``origin = [lat_deg, lon_deg, alt_m]`` as a float64 ``[3]`` array, or a ValueError
    naming ``name`` and the accepted ranges (lat in [-90, 90], lon in [-180, 180], alt
    finite)."""
    try:
        o = np.asarray(origin, dtype=np.float64)
    except (TypeError, ValueError):
        o = None
    if o is None or o.shape != (3,):
        raise ValueError(f"{name} must be [latitude_deg, longitude_deg, altitude_m]; "
                         f"got {origin!r}")
    lat, lon, alt = (float(v) for v in o)
    if not (math.isfinite(lat) and -90.0 <= lat <= 90.0):
        raise ValueError(f"{name}: latitude must be in [-90, 90] degrees; got {lat}")
    if not (math.isfinite(lon) and -180.0 <= lon <= 180.0):
        raise ValueError(f"{name}: longitude must be in [-180, 180] degrees; got {lon}")
    if not math.isfinite(alt):
        raise ValueError(f"{name}: altitude must be a finite number of metres; got {alt}")
    return o


def geodetic_to_ecef(llh: Any) -> np.ndarray:
    """``[..., 3]`` geodetic (deg, deg, m) -> ``[..., 3]`` ECEF metres (closed form)."""
    llh = np.asarray(llh, dtype=np.float64)
    lat, lon, h = np.radians(llh[..., 0]), np.radians(llh[..., 1]), llh[..., 2]
    s, c = np.sin(lat), np.cos(lat)
    n = WGS84_A / np.sqrt(1.0 - WGS84_E2 * s * s)   # prime-vertical radius of curvature
    return np.stack([(n + h) * c * np.cos(lon), (n + h) * c * np.sin(lon),
                     (n * (1.0 - WGS84_E2) + h) * s], axis=-1)


def ecef_to_geodetic(xyz: Any, *, max_iter: int = 10) -> np.ndarray:
    """``[..., 3]`` ECEF metres -> ``[..., 3]`` geodetic (deg, deg, m): Bowring's formula
    iterated to its fixed point (module docstring). Longitude in (-180, 180]."""
    xyz = np.asarray(xyz, dtype=np.float64)
    x, y, z = xyz[..., 0], xyz[..., 1], xyz[..., 2]
    p = np.hypot(x, y)
    beta = np.arctan2(z, (1.0 - WGS84_F) * p)
    lat = np.zeros_like(p)
    for _ in range(max_iter):
        sb, cb = np.sin(beta), np.cos(beta)
        new = np.arctan2(z + _EP2 * WGS84_B * sb ** 3, p - WGS84_E2 * WGS84_A * cb ** 3)
        done = np.all(np.abs(new - lat) < 1e-15)
        lat = new
        beta = np.arctan2((1.0 - WGS84_F) * np.sin(lat), np.cos(lat))
        if done:
            break
    s = np.sin(lat)
    h = p * np.cos(lat) + z * s - WGS84_A * np.sqrt(1.0 - WGS84_E2 * s * s)
    return np.stack([np.degrees(lat), np.degrees(np.arctan2(y, x)), h], axis=-1)


def enu_rotation(lat_deg: float, lon_deg: float) -> np.ndarray:
    """``[3, 3]`` rotation R with rows (east, north, up) unit vectors in ECEF at the geodetic
    point: ``enu = R @ (ecef - ecef_origin)``, ``ecef = R.T @ enu + ecef_origin``."""
    lat, lon = math.radians(lat_deg), math.radians(lon_deg)
    sl, cl, so, co = math.sin(lat), math.cos(lat), math.sin(lon), math.cos(lon)
    return np.array([[-so, co, 0.0],
                     [-sl * co, -sl * so, cl],
                     [cl * co, cl * so, sl]])


def ecef_to_enu(xyz: Any, origin: Any) -> np.ndarray:
    """``[..., 3]`` ECEF metres -> local ENU metres about ``origin = [lat, lon, alt]``."""
    o = check_origin(origin)
    d = np.asarray(xyz, dtype=np.float64) - geodetic_to_ecef(o)
    return d @ enu_rotation(o[0], o[1]).T


def enu_to_ecef(enu: Any, origin: Any) -> np.ndarray:
    """``[..., 3]`` local ENU metres about ``origin`` -> ECEF metres."""
    o = check_origin(origin)
    return np.asarray(enu, dtype=np.float64) @ enu_rotation(o[0], o[1]) + geodetic_to_ecef(o)


def local_to_geodetic(xyz: Any, origin: Any) -> np.ndarray:
    """``[..., 3]`` local scene metres (x east, y north, z up) -> geodetic (deg, deg, m)."""
    return ecef_to_geodetic(enu_to_ecef(xyz, origin))


def geodetic_to_local(llh: Any, origin: Any) -> np.ndarray:
    """``[..., 3]`` geodetic (deg, deg, m) -> local scene metres (x east, y north, z up)."""
    return ecef_to_enu(geodetic_to_ecef(llh), origin)
