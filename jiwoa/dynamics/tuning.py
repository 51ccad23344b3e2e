"""Gradient-based tuning with optax (section 5.3): PID gains, and a planned path polished by the
flown tracking error.

* :func:`tune_gains`: Adam on the logarithms of selected gains (so they stay positive), the
  loss being the mean RMS position tracking error of rollouts over a set of training
  references (one vmapped, differentiated rollout per step). Evaluate on held-out references
  with :func:`mean_rms_error`.
* :func:`polish_path`: Adam on a planned decision vector, the loss being the path cost
  (:func:`jiwoa.uav.path.evaluate`, penalties included) plus ``weight`` x the RMS tracking
  error of the path flown (reference by arc length, cascaded PID, rollout). Returns the
  polished vector and both scores; callers keep it only if it stays feasible.

Gradients flow through the rollout's ``lax.scan`` (``checkpoint=True`` keeps memory flat) and
through the arc-length reference; the controller's saturations are smooth.
"""

from __future__ import annotations

from typing import Any, Sequence

import jax
import jax.numpy as jnp
import numpy as np
import optax

from jiwoa.dynamics import reference as reference_mod
from jiwoa.dynamics.control import Gains
from jiwoa.dynamics.rollout import Reference
from jiwoa.dynamics.rollout import rollout as _rollout
from jiwoa.dynamics.vehicle import VehicleParams
from jiwoa.uav.path import decode, evaluate, sample

__all__ = ["TUNED_FIELDS", "tune_gains", "mean_rms_error", "polish_path"]

TUNED_FIELDS = ("position_p_xy", "position_p_z", "velocity_p_xy", "velocity_d_xy",
                "velocity_p_z", "attitude_p_rp", "rate_p_rp")


def _rms(vehicle, gains, ref, dt, checkpoint):
    flight = _rollout(vehicle, gains, ref, dt=dt, checkpoint=checkpoint)
    err2 = jnp.sum((flight.position - ref.position) ** 2, axis=-1)
    return jnp.sqrt(jnp.mean(err2))


def mean_rms_error(vehicle: VehicleParams, gains: Gains, references: Reference,
                   dt: float) -> float:
    """Mean over stacked references (leading axis) of the RMS position error."""
    f = jax.jit(jax.vmap(lambda r: _rms(vehicle, gains, r, dt, False)))
    return float(jnp.mean(f(references)))


def _adam(loss, x0, learning_rate, steps: int):
    """``steps`` Adam steps on ``loss`` from ``x0`` as ONE compiled ``lax.scan`` (no host
    round-trip per step); non-finite gradient entries are zeroed. Returns the final point
    and the loss before each step ``[steps]``."""
    opt = optax.adam(learning_rate)

    def step(carry, _):
        x, state = carry
        value, grad = jax.value_and_grad(loss)(x)
        grad = jnp.where(jnp.isfinite(grad), grad, 0.0)
        upd, state = opt.update(grad, state, x)
        return (optax.apply_updates(x, upd), state), value

    run = jax.jit(lambda x: jax.lax.scan(step, (x, opt.init(x)), None, length=steps))
    (x, _), history = run(x0)
    return x, np.asarray(history)


def _with(gains: Gains, fields, logs):
    return gains._replace(**{k: jnp.exp(v) for k, v in zip(fields, logs)})


def tune_gains(vehicle: VehicleParams, references: Reference, *, dt: float,
               gains: Gains = Gains(), fields: Sequence[str] = TUNED_FIELDS,
               steps: int = 30, learning_rate: float = 0.05) -> tuple[Gains, np.ndarray]:
    """Adam on ``log(gain)`` of ``fields``; returns the tuned gains and the loss per step."""
    for f in fields:
        if f not in Gains._fields:
            raise ValueError(f"unknown gain {f!r}; accepted: {', '.join(Gains._fields)}")
    if not isinstance(steps, int) or steps < 1:
        raise ValueError(f"steps must be an integer >= 1; got {steps!r}")
    dtype = references.position.dtype
    logs = jnp.log(jnp.asarray([float(getattr(gains, f)) for f in fields], dtype))
    base = Gains(*(jnp.asarray(v, dtype) for v in gains))

    def loss(logs):
        g = _with(base, fields, logs)
        return jnp.mean(jax.vmap(lambda r: _rms(vehicle, g, r, dt, True))(references))

    logs, history = _adam(loss, logs, learning_rate, steps)
    return _with(base, fields, logs), history


def polish_path(x0, scene, cost, config, vehicle: VehicleParams, gains: Gains = Gains(), *,
                speed: float, accel: float, dt: float, num_steps: int, weight: float = 1.0,
                steps: int = 40, learning_rate: float | None = None,
                altitude: float = 1.0) -> dict[str, Any]:
    """Polish one planned decision vector by Adam on cost + weight x flown RMS error.

    ``learning_rate`` default: 0.2% of the decision box's largest side per step. Returns a
    dict: ``x`` (polished), ``history`` (loss per step), ``before`` / ``after`` (path terms as
    floats and the flown RMS error).
    """
    if not isinstance(steps, int) or steps < 1:
        raise ValueError(f"steps must be an integer >= 1; got {steps!r}")
    x0 = jnp.asarray(x0, scene.lower.dtype)
    lr = learning_rate if learning_rate is not None else 0.002 * float(
        jnp.max(scene.upper - scene.lower))

    def flown_rms(x):
        pts = sample(decode(x, scene, config), config)
        pts = pts[:, :2] if scene.ndim == 2 else pts
        ref = reference_mod.from_samples(pts, speed=speed, accel=accel, dt=dt,
                                         num_steps=num_steps, altitude=altitude)
        return _rms(vehicle, gains, ref, dt, True)

    def loss(x):
        return evaluate(x, scene, cost, config).cost + weight * flown_rms(x)

    score = jax.jit(lambda x: (evaluate(x, scene, cost, config), flown_rms(x)))

    def summary(x):
        terms, rms = score(x)
        return {"cost": float(terms.cost), "length": float(terms.length),
                "feasible": bool(terms.feasible), "min_clearance": float(terms.min_clearance),
                "max_turn": float(terms.max_turn), "flown_rms_error": float(rms)}

    before = summary(x0)
    x, history = _adam(loss, x0, lr, steps)
    return {"x": np.asarray(x), "history": np.asarray(history), "before": before,
            "after": summary(x)}
