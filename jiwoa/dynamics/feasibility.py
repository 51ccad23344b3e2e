"""Fly planned paths and check them (section 5.3): the flown, not the planned, trajectory.

:func:`fly` turns a planned path (dense spline samples in scene coordinates) into a
time-parameterised reference (:func:`jiwoa.dynamics.reference.from_samples`: arc length,
trapezoidal speed profile), flies it with the cascaded PID (:func:`jiwoa.dynamics.rollout`)
and reports (:class:`FlightReport`):

* ``max_error``, ``rms_error``: position tracking error against the reference (m);
* ``max_tilt``: largest angle between body z and world z (rad);
* ``saturated_fraction``: fraction of control steps with at least one rotor command outside
  ``[0, max_rotor_speed]`` or the collective-thrust set-point at its limit;
* ``min_clearance``: the smallest certified clearance (:func:`jiwoa.uav.path.segment_clearance`)
  of the flown polyline, sampled every ``clearance_stride`` steps, to every obstacle and the
  terrain (m): a certified lower bound of the Euclidean distance from every point of that
  polyline (terrain included: the same bound as the cost's); ``collision``: below the scene's
  safety radius;
* ``crashed``: a surface was touched (clearance < 0), the floor or ceiling of a 3-D box was
  crossed, or the vehicle tilted past 90 degrees;
* ``reached`` / ``flight_time``: the first time the vehicle is within ``goal_tolerance`` of the
  goal (the horizon when never; ``reached`` False);
* ``energy``: a rotor-power proxy, sum over rotors and steps of ``km w^3 dt`` (J: the drag
  torque times the rotor speed) up to ``flight_time``;
* ``planned_time``: the reference's arrival time (the paper's "minimal flight time" objective
  as planned).

``feasible`` = reached and not crashed and no collision. Everything is jit/vmap-able: one
compiled call flies every trial's path (:func:`fly_batch`) or one path under many payloads
(:func:`payload_sweep`). Each takes ``compile="auto" | "fast" | "full"``, the XLA optimisation
level (:mod:`jiwoa.compilation`; "auto": full once flights x control steps are expected to run
for 2 s or more).
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jiwoa import compilation
from jiwoa.dynamics import reference as reference_mod
from jiwoa.dynamics.rollout import rollout as _rollout
from jiwoa.dynamics.control import Gains
from jiwoa.dynamics.vehicle import VehicleParams, crazyflie, outdoor
from jiwoa.uav.path import segment_clearance
from jiwoa.uav.scene import Scene

__all__ = ["FlightSettings", "FlightReport", "fly", "fly_batch", "payload_sweep",
           "payload_flights", "horizon", "VEHICLES"]

VEHICLES = {"crazyflie": crazyflie, "outdoor": outdoor}


@dataclasses.dataclass(frozen=True)
class FlightSettings:
    """How planned paths are flown (static: hashable, part of the compiled program's key)."""

    vehicle: str = "outdoor"
    speed: float = 5.0            # m/s, cruise speed of the reference
    accel: float = 3.0            # m/s^2, along-path acceleration limit
    dt: float = 1.0 / 500.0       # s, control and integration step
    settle_s: float = 5.0         # s flown after the planned arrival
    goal_tolerance: float = 0.5   # m
    altitude: float = 1.0         # m, flight altitude of 2-D plans
    clearance_stride: int = 10    # steps between clearance checks of the flown path

    def __post_init__(self):
        if self.vehicle not in VEHICLES:
            raise ValueError(f"vehicle must be one of {', '.join(VEHICLES)}; got "
                             f"{self.vehicle!r}")
        for name in ("speed", "accel", "settle_s", "goal_tolerance"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ValueError(f"{name} must be a positive number; got {v!r}")
        if not isinstance(self.dt, (int, float)) or not 0 < self.dt <= 1.0 / 240.0:
            raise ValueError(f"dt must be in (0, 1/240] s (>= 240 Hz); got {self.dt!r}")
        if not isinstance(self.clearance_stride, int) or self.clearance_stride < 1:
            raise ValueError(f"clearance_stride must be an integer >= 1; got "
                             f"{self.clearance_stride!r}")

    def make_vehicle(self, payload: float = 0.0) -> VehicleParams:
        return VEHICLES[self.vehicle](payload=payload)


class FlightReport(NamedTuple):
    max_error: jax.Array
    rms_error: jax.Array
    max_tilt: jax.Array
    saturated_fraction: jax.Array
    min_clearance: jax.Array
    collision: jax.Array
    crashed: jax.Array
    reached: jax.Array
    flight_time: jax.Array
    energy: jax.Array
    planned_time: jax.Array

    @property
    def feasible(self):
        return self.reached & ~self.crashed & ~self.collision


def horizon(samples: np.ndarray, settings: FlightSettings) -> int:
    """Control steps that cover the slowest planned path's arrival plus ``settle_s``."""
    pts = np.asarray(samples, dtype=np.float64)
    seg = np.linalg.norm(np.diff(pts, axis=-2), axis=-1).sum(axis=-1)
    longest = float(np.max(seg)) if seg.size else 0.0
    t = float(reference_mod.minimum_time(longest, settings.speed, settings.accel))
    return int(math.ceil((t + settings.settle_s) / settings.dt)) + 1


def _report(flight, ref, scene: Scene, settings: FlightSettings, vehicle: VehicleParams):
    dt = settings.dt
    err = jnp.sqrt(jnp.sum((flight.position - ref.position) ** 2, axis=-1))
    scene_pts = reference_mod.ned_to_scene(flight.position[:: settings.clearance_stride])
    if scene.ndim == 2:
        scene_pts = scene_pts.at[:, 2].set(0.0)
    a, b = scene_pts[:-1], scene_pts[1:]
    clear = jnp.min(segment_clearance(a, b, scene))
    crashed = (clear < 0) | (jnp.max(flight.tilt) > jnp.pi / 2)
    if scene.ndim == 3:
        z = scene_pts[:, 2]
        crashed = crashed | (jnp.min(z) < scene.lower[2]) | (jnp.max(z) > scene.upper[2])
    goal = reference_mod.scene_to_ned(_endpoint(scene.goal, scene, settings))
    near = jnp.sqrt(jnp.sum((flight.position - goal[None]) ** 2, axis=-1)) <= \
        settings.goal_tolerance
    reached = jnp.any(near)
    first = jnp.argmax(near)
    t_reach = jnp.where(reached, first * dt, flight.position.shape[0] * dt)
    km = jnp.asarray(vehicle.torque_coefficient, flight.rotor_speed.dtype)
    until = (jnp.arange(flight.position.shape[0]) * dt <= t_reach)[:, None]
    energy = jnp.sum(jnp.where(until, km * jnp.abs(flight.rotor_speed) ** 3, 0.0)) * dt
    return FlightReport(
        max_error=jnp.max(err), rms_error=jnp.sqrt(jnp.mean(err ** 2)),
        max_tilt=jnp.max(flight.tilt),
        saturated_fraction=jnp.mean(jnp.any(flight.rotor_saturated, axis=-1)
                                    | flight.thrust_saturated),
        min_clearance=clear, collision=clear < scene.safety_radius, crashed=crashed,
        reached=reached, flight_time=t_reach, energy=energy, planned_time=ref.arrival)


def _endpoint(p, scene, settings):
    p = jnp.asarray(p)
    if scene.ndim == 2:
        return p.at[2].set(settings.altitude)
    return p


def _fly(samples, scene, vehicle, gains, settings: FlightSettings, num_steps: int):
    pts = samples[:, :2] if scene.ndim == 2 else samples
    ref = reference_mod.from_samples(pts, speed=settings.speed, accel=settings.accel,
                                     dt=settings.dt, num_steps=num_steps,
                                     altitude=settings.altitude)
    flight = _rollout(vehicle, gains, ref, dt=settings.dt)
    return flight, ref, _report(flight, ref, scene, settings, vehicle)


fly_program = compilation.Program(_fly, static_argnums=(4, 5), name="fly")


def _level(compile: str, num_flights: int, num_steps: int) -> int:
    return compilation.choose_level(compile, "rollout", float(num_flights) * num_steps)


def fly(samples, scene: Scene, *, settings: FlightSettings = FlightSettings(),
        vehicle: VehicleParams | None = None, gains: Gains = Gains(), num_steps: int | None = None,
        compile: str = "auto"):
    """Fly one planned path ``[M, ndim]`` (scene coordinates): ``(Flight, Reference, report)``."""
    compilation.check_mode(compile)
    samples = jnp.asarray(samples, scene.lower.dtype)
    _check_samples(samples, scene)
    vehicle = settings.make_vehicle() if vehicle is None else vehicle
    n = horizon(np.asarray(samples), settings) if num_steps is None else int(num_steps)
    return fly_program(_level(compile, 1, n), samples, scene, vehicle, gains, settings, n)


def _check_samples(samples, scene):
    if samples.ndim < 2 or samples.shape[-1] != scene.ndim or samples.shape[-2] < 2:
        raise ValueError(f"samples must have shape [..., num_samples >= 2, {scene.ndim}]; got "
                         f"{tuple(samples.shape)}")
    if not bool(jnp.all(jnp.isfinite(samples))):
        raise ValueError("samples must be finite")


def _fly_reports(samples, scene, vehicle, gains, settings, num_steps):
    return jax.vmap(lambda s: _fly(s, scene, vehicle, gains, settings, num_steps)[2])(samples)


fly_batch_program = compilation.Program(_fly_reports, static_argnums=(4, 5), name="fly_batch")


def fly_batch(samples, scene: Scene, *, settings: FlightSettings = FlightSettings(),
              vehicle: VehicleParams | None = None, gains: Gains = Gains(),
              num_steps: int | None = None, compile: str = "auto") -> FlightReport:
    """Fly every path of ``samples [B, M, ndim]`` as one compiled call: reports ``[B]``."""
    compilation.check_mode(compile)
    samples = jnp.asarray(samples, scene.lower.dtype)
    _check_samples(samples, scene)
    vehicle = settings.make_vehicle() if vehicle is None else vehicle
    n = horizon(np.asarray(samples), settings) if num_steps is None else int(num_steps)
    level = _level(compile, samples.shape[0] if samples.ndim == 3 else 1, n)
    return fly_batch_program(level, samples, scene, vehicle, gains, settings, n)


def _payload_reports(samples, scene, vehicle, gains, settings, num_steps, payloads):
    def one(m):
        flown = vehicle._replace(payload=m)
        return _fly(samples, scene, flown, gains, settings, num_steps)[2]
    return jax.vmap(one)(payloads)


payload_program = compilation.Program(_payload_reports, static_argnums=(4, 5),
                                      name="payload_sweep")


def payload_sweep(samples, scene: Scene, payloads, *, settings: FlightSettings = FlightSettings(),
                  gains: Gains = Gains(), num_steps: int | None = None,
                  compile: str = "auto") -> FlightReport:
    """Fly one path with every payload mass (kg) in ``payloads`` (one vmap): reports ``[P]``.

    The controller knows the loaded mass (its hover thrust includes the payload): the paper's
    "balanced payload" case. Payloads the rotors cannot lift show up as saturation, large
    tracking errors, or the goal never reached, not as NaN.
    """
    return payload_program(*_payload_args(samples, scene, payloads, settings, gains,
                                          num_steps, compile))


def _payload_args(samples, scene, payloads, settings, gains, num_steps, compile):
    """Checked arguments ``(level, samples, scene, vehicle, gains, settings, n, payloads)`` of
    the payload programs (ValueErrors name the parameter, before anything compiles)."""
    compilation.check_mode(compile)
    samples = jnp.asarray(samples, scene.lower.dtype)
    _check_samples(samples, scene)
    payloads = np.asarray(payloads, dtype=np.float64)
    if payloads.ndim != 1 or not np.all(np.isfinite(payloads)) or np.any(payloads < 0):
        raise ValueError(f"payloads must be a 1-D list of finite masses >= 0 kg; got {payloads}")
    n = horizon(np.asarray(samples), settings) if num_steps is None else int(num_steps)
    return (_level(compile, len(payloads), n), samples, scene, settings.make_vehicle(), gains,
            settings, n, jnp.asarray(payloads, scene.lower.dtype))


def _payload_flights(samples, scene, vehicle, gains, settings, num_steps, payloads):
    def one(m):
        flight, ref, report = _fly(samples, scene, vehicle._replace(payload=m), gains, settings,
                                   num_steps)
        return flight, ref, report
    # the reference does not depend on the payload: returned once
    return jax.vmap(one, out_axes=(0, None, 0))(payloads)


payload_flights_program = compilation.Program(_payload_flights, static_argnums=(4, 5),
                                              name="payload_flights")


def payload_flights(samples, scene: Scene, payloads, *,
                    settings: FlightSettings = FlightSettings(), gains: Gains = Gains(),
                    num_steps: int | None = None, compile: str = "auto"):
    """:func:`fly` and :func:`payload_sweep` of one path in ONE compiled call:
    ``(Flight [P, T, ...], Reference, FlightReport [P])``, one flight per payload mass.

    ``jiwoa plan`` uses it to draw the flown path (payload 0) and sweep the payloads with one
    program instead of two (a rollout program compiles for 3-5 s)."""
    return payload_flights_program(*_payload_args(samples, scene, payloads, settings, gains,
                                                  num_steps, compile))
