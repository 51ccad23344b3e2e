"""jiwoa.dynamics.reference: time-parameterised references from planned B-spline samples."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from jiwoa.dynamics import reference
from jiwoa.uav import spline

DT = 0.01
STEPS = 4096          # 40.95 s horizon
SAMPLES = 128
NODES = 6             # start, 4 waypoints, goal
S_MATRIX = spline.interpolation_matrix(NODES, SAMPLES)

fly = jax.jit(reference.from_samples, static_argnames=("num_steps",))


def _fly_loss(samples):
    r = reference.from_samples(samples, speed=2.0, accel=1.0, dt=0.1, num_steps=STEPS)
    return (jnp.sum(r.position ** 2) + jnp.sum(r.velocity) + jnp.sum(r.acceleration)
            + jnp.sum(r.yaw) + r.arrival)


fly_grad = jax.jit(jax.grad(_fly_loss))
fly_batch = jax.jit(jax.vmap(lambda x, v, a: reference.from_samples(
    x, speed=v, accel=a, dt=DT, num_steps=STEPS)))


def planned_path(seed: int) -> np.ndarray:
    """A planner-like path (scene): cubic spline through waypoints offset perpendicular to the
    start-goal line, as in the planner's "perpendicular" frame."""
    rng = np.random.default_rng(seed)
    start = np.array([0.0, 0.0, rng.uniform(2, 8)])
    goal = np.array([40.0, 30.0, rng.uniform(2, 8)])
    frac = (np.arange(1, NODES - 1) / (NODES - 1))[:, None]
    side = np.array([-0.6, 0.8, 0.0])                         # horizontal normal of the line
    offsets = (rng.uniform(-5, 5, (NODES - 2, 1)) * side[None]
               + rng.uniform(-1.5, 1.5, (NODES - 2, 1)) * np.array([[0.0, 0.0, 1.0]]))
    nodes = np.concatenate([start[None], start + frac * (goal - start) + offsets, goal[None]])
    return (S_MATRIX @ nodes).astype(np.float32)


def max_turn(samples_ned: np.ndarray) -> float:
    seg = np.diff(samples_ned, axis=0)
    seg = seg[np.linalg.norm(seg, axis=1) > 0]
    u = seg / np.linalg.norm(seg, axis=1, keepdims=True)
    return float(np.arccos(np.clip(np.sum(u[1:] * u[:-1], axis=1), -1, 1)).max())


def polyline_distance(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    a, b = poly[:-1][None], poly[1:][None]                    # [1, K, 3]
    p = points[:, None]                                       # [T, 1, 3]
    ab = b - a
    den = np.maximum(np.sum(ab * ab, axis=-1), 1e-30)
    t = np.clip(np.sum((p - a) * ab, axis=-1) / den, 0, 1)[..., None]
    return np.linalg.norm(p - (a + t * ab), axis=-1).min(axis=1)


def trapezoid(t, length, speed, accel):
    """NumPy oracle: s, s', s'' of the rest-to-rest trapezoid."""
    vp = min(speed, np.sqrt(accel * length))
    ta = vp / accel
    tc = (length - vp * vp / accel) / speed if vp == speed else 0.0
    total = 2 * ta + tc
    s, v, a = np.zeros_like(t), np.zeros_like(t), np.zeros_like(t)
    for i, ti in enumerate(t):
        if ti < ta:
            s[i], v[i], a[i] = 0.5 * accel * ti ** 2, accel * ti, accel
        elif ti <= ta + tc:
            s[i], v[i], a[i] = 0.5 * vp * ta + vp * (ti - ta), vp, 0.0
        elif ti < total:
            r = total - ti
            s[i], v[i], a[i] = length - 0.5 * accel * r ** 2, accel * r, -accel
        else:
            s[i], v[i], a[i] = length, 0.0, 0.0
    return s, v, a, total


def wrap(x):
    return (x + np.pi) % (2 * np.pi) - np.pi


# --------------------------------------------------------------------------- frames


def test_scene_to_ned_is_a_proper_rotation_and_its_own_inverse():
    m = reference.scene_to_ned(np.eye(3)).T                   # columns: images of x, y, z
    np.testing.assert_array_equal(m, [[0, 1, 0], [1, 0, 0], [0, 0, -1]])
    assert np.isclose(np.linalg.det(m), 1.0)
    # NED axes are right-handed: n x e = d
    n, e, d = (reference.ned_to_scene(v) for v in np.eye(3))
    np.testing.assert_allclose(np.cross(n, e), d)
    pts = np.random.default_rng(0).normal(size=(4, 5, 3))
    np.testing.assert_array_equal(reference.ned_to_scene(reference.scene_to_ned(pts)), pts)
    j = reference.scene_to_ned(jnp.asarray(pts, jnp.float32))
    assert isinstance(j, jax.Array) and isinstance(reference.scene_to_ned(pts), np.ndarray)
    np.testing.assert_allclose(np.asarray(j), reference.scene_to_ned(pts), rtol=1e-6)
    np.testing.assert_array_equal(reference.scene_to_ned(np.array([1.0, 2.0])), [2.0, 1.0])
    with pytest.raises(ValueError, match="points"):
        reference.scene_to_ned(np.zeros((3, 4)))


def test_climb_in_scene_z_descends_in_ned_d():
    z = np.linspace(0, 10, SAMPLES)
    x = np.stack([np.linspace(0, 2, SAMPLES), np.zeros(SAMPLES), z], axis=1)
    r = fly(x, speed=2.0, accel=1.0, dt=DT, num_steps=STEPS)
    d = np.asarray(r.position[:, 2])
    assert d[0] == 0 and np.isclose(d[-1], -10, atol=1e-5)
    assert np.all(np.diff(d) <= 1e-6) and np.all(np.asarray(r.velocity[:, 2]) <= 1e-6)


# --------------------------------------------------------------------------- profile


@pytest.mark.parametrize("length,speed,accel", [(10.0, 2.0, 1.0),     # trapezoid
                                                (2.0, 2.0, 1.0),      # triangle
                                                (4.0, 2.0, 1.0)])     # exactly no cruise
def test_straight_line_matches_analytic_trapezoid(length, speed, accel):
    direction = np.array([3.0, -4.0, 12.0]) / 13.0            # scene
    x = (np.linspace(0, length, SAMPLES)[:, None] * direction[None]).astype(np.float32)
    dt, n = DT, STEPS
    r = fly(x, speed=speed, accel=accel, dt=dt, num_steps=n)
    t = np.arange(n) * dt
    s, v, a, total = trapezoid(t, length, speed, accel)
    u = reference.scene_to_ned(direction)[None]
    np.testing.assert_allclose(float(r.arrival), total, rtol=1e-6)
    np.testing.assert_allclose(float(r.arrival), reference.minimum_time(length, speed, accel),
                               rtol=1e-6)
    np.testing.assert_allclose(r.position, s[:, None] * u, atol=2e-5 * length)
    np.testing.assert_allclose(r.velocity, v[:, None] * u, atol=1e-5 * speed)
    near = np.abs(t - speed / accel) < 1.5 * dt                  # phase switches
    near |= np.abs(t - (total - min(speed, np.sqrt(accel * length)) / accel)) < 1.5 * dt
    near |= np.abs(t - total) < 1.5 * dt
    np.testing.assert_allclose(r.acceleration[~near], a[~near][:, None] * u, atol=1e-3 * accel)
    np.testing.assert_allclose(r.yaw, np.arctan2(u[0, 1], u[0, 0]), atol=2e-5)


def test_minimum_time_numpy_and_jax():
    assert reference.minimum_time(10.0, 2.0, 1.0) == pytest.approx(7.0)
    assert reference.minimum_time(2.0, 2.0, 1.0) == pytest.approx(2 * np.sqrt(2))
    assert reference.minimum_time(0.0, 2.0, 1.0) == 0.0
    lengths = np.array([0.0, 1.0, 4.0, 9.0])
    out = reference.minimum_time(lengths, 2.0, 1.0)
    assert isinstance(out, np.ndarray)
    np.testing.assert_allclose(out, [0, 2, 4, 6.5])
    j = jax.jit(jax.vmap(reference.minimum_time, in_axes=(0, None, None)))(
        jnp.asarray(lengths, jnp.float32), 2.0, 1.0)
    np.testing.assert_allclose(j, out, rtol=1e-6)
    g = jax.grad(reference.minimum_time, argnums=(0, 1, 2))(jnp.float32(0.0), 2.0, 1.0)
    assert all(np.isfinite(x) for x in g)
    # trapezoid: dT/dL = 1 / speed
    assert float(jax.grad(reference.minimum_time)(jnp.float32(10.0), 2.0, 1.0)) == \
        pytest.approx(0.5)
    with pytest.raises(ValueError, match="length"):
        reference.minimum_time(-1.0, 1.0, 1.0)
    with pytest.raises(ValueError, match="speed"):
        reference.minimum_time(1.0, 0.0, 1.0)
    with pytest.raises(ValueError, match="accel"):
        reference.minimum_time(1.0, 1.0, np.nan)


def test_arc_length():
    x = np.array([[0.0, 0, 0], [3, 4, 0], [3, 4, 0], [3, 4, 12]])
    np.testing.assert_allclose(reference.arc_length(x), 17.0)
    np.testing.assert_allclose(reference.arc_length(x, cumulative=True), [0, 5, 5, 17])
    batch = np.stack([x, 2 * x])
    np.testing.assert_allclose(reference.arc_length(batch), [17, 34])
    g = jax.grad(reference.arc_length)(jnp.asarray(x, jnp.float32))
    assert np.all(np.isfinite(g))
    np.testing.assert_allclose(reference.arc_length(np.array([[0, 0], [3, 4]])), 5.0)


# --------------------------------------------------------------------------- properties


@given(seed=st.integers(0, 2 ** 31 - 1), speed=st.floats(2.0, 5.0), accel=st.floats(0.5, 3.0))
def test_planned_path_properties(seed, speed, accel):
    x = planned_path(seed)
    poly = reference.scene_to_ned(x)
    r = fly(x, speed=speed, accel=accel, dt=DT, num_steps=STEPS)
    p, v, a, yaw = (np.asarray(y, np.float64) for y in r[:4])
    arrival = float(r.arrival)
    assert arrival < (STEPS - 1) * DT
    length = float(reference.arc_length(x))
    np.testing.assert_allclose(arrival, reference.minimum_time(length, speed, accel), rtol=1e-5)
    for y in (p, v, a, yaw):
        assert np.all(np.isfinite(y))

    # start, goal, on the polyline, at rest after arrival
    np.testing.assert_allclose(p[0], poly[0], atol=1e-5)
    after = np.arange(STEPS) * DT >= arrival
    assert after.sum() > 10
    np.testing.assert_allclose(p[after], np.broadcast_to(poly[-1], p[after].shape), atol=1e-4)
    np.testing.assert_array_equal(v[after], 0.0)
    np.testing.assert_array_equal(a[after], 0.0)
    assert np.all(polyline_distance(p, poly) < 1e-4)
    np.testing.assert_array_equal(v[0], 0.0)

    # limits: speed, along-path (tangential) acceleration
    sp = np.linalg.norm(v, axis=1)
    assert sp.max() <= speed * (1 + 1e-5)
    moving = sp > 1e-3 * speed
    tangential = np.sum(a[moving] * v[moving], axis=1) / sp[moving]
    assert np.abs(tangential).max() <= accel * (1 + 1e-3)
    # |v| follows the trapezoid exactly
    _, s_dot, _, _ = trapezoid(np.arange(STEPS) * DT, length, speed, accel)
    np.testing.assert_allclose(sp, s_dot, atol=1e-4 * speed)

    # velocity ~ d position / dt: the tangent is within half a turning angle of the chord
    phi = max_turn(poly)
    fd_v = (p[2:] - p[:-2]) / (2 * DT)
    err_v = np.linalg.norm(fd_v - v[1:-1], axis=1)
    assert err_v.max() <= speed * phi + accel * DT + 1e-3, (err_v.max(), phi)
    # acceleration ~ d velocity / dt: exact derivative between jumps (samples, phase switches),
    # so each step's increment is within half the step's jump of the trapezoid rule
    dv = v[1:] - v[:-1]
    rule = DT * (a[1:] + a[:-1]) / 2
    jump = np.linalg.norm(a[1:] - a[:-1], axis=1)
    err_a = np.linalg.norm(dv - rule, axis=1)
    assert np.all(err_a <= DT * (jump + 0.02 * accel) + 1e-5), (err_a / DT).max()
    drift = np.linalg.norm(v[0] + np.cumsum(rule, axis=0) - v[1:], axis=1)
    assert drift.max() < 0.02 * speed

    # yaw: continuous, heading of the horizontal velocity where moving
    assert np.abs(np.diff(yaw)).max() < 0.5                  # no 2 pi jumps
    horizontal = np.linalg.norm(v[:, :2], axis=1) > 0.05 * speed
    heading = np.arctan2(v[:, 1], v[:, 0])
    assert np.abs(wrap(yaw - heading))[horizontal].max() < 2e-3
    np.testing.assert_array_equal(yaw[after], yaw[-1])


def test_circle_centripetal_acceleration_and_unwrapped_yaw():
    radius, speed, accel = 5.0, 3.0, 2.0
    th = np.linspace(0, 4 * np.pi, SAMPLES)                   # two full turns, CCW in scene
    x = np.stack([radius * np.cos(th), radius * np.sin(th), np.full_like(th, 3.0)], axis=1)
    r = fly(x.astype(np.float32), speed=speed, accel=accel, dt=DT, num_steps=STEPS)
    p, v, a, yaw = (np.asarray(y, np.float64) for y in r[:4])
    sp = np.linalg.norm(v, axis=1)
    moving = sp > 1e-3
    assert np.sum(np.abs(sp - speed) < 1e-4) > 1000               # cruising most of the time
    centre = reference.scene_to_ned(np.array([0.0, 0.0, 3.0]))[None]
    inward = (centre - p) / np.linalg.norm(centre - p, axis=1, keepdims=True)
    unit = v[moving] / sp[moving][:, None]
    # velocity tangent to the circle; normal acceleration s'^2 / r towards the centre (ends too)
    np.testing.assert_allclose(np.sum(unit * inward[moving], axis=1), 0.0, atol=1e-5)
    normal = a[moving] - np.sum(a[moving] * unit, axis=1, keepdims=True) * unit
    np.testing.assert_allclose(normal, (sp[moving] ** 2 / radius)[:, None] * inward[moving],
                               atol=5e-3)
    # CCW seen from above in the scene is a decreasing NED yaw; two turns: -4 pi, no jumps
    assert np.all(np.diff(yaw) <= 1e-6) and np.abs(np.diff(yaw)).max() < 0.01
    np.testing.assert_allclose(yaw[-1] - yaw[0], -4 * np.pi, atol=1e-4)
    np.testing.assert_allclose(yaw[0], 0.0, atol=1e-4)        # heading north at (r, 0)


def test_two_d_samples_fly_at_altitude():
    th = np.linspace(0, np.pi, SAMPLES)
    x = np.stack([10 * np.cos(th), 10 * np.sin(th)], axis=1).astype(np.float32)
    r = fly(x, speed=2.0, accel=1.0, dt=DT, num_steps=STEPS, altitude=5.0)
    np.testing.assert_allclose(r.position[:, 2], -5.0)
    np.testing.assert_allclose(r.velocity[:, 2], 0.0, atol=1e-6)
    np.testing.assert_allclose(r.acceleration[:, 2], 0.0, atol=1e-5)
    r3 = fly(np.concatenate([x, np.full((SAMPLES, 1), 5.0, np.float32)], axis=1),
             speed=2.0, accel=1.0, dt=DT, num_steps=STEPS)
    for u, w in zip(r, r3):
        np.testing.assert_allclose(u, w, atol=1e-6)


def test_truncated_horizon_reports_late_arrival():
    x = planned_path(3)
    r = fly(x, speed=1.0, accel=1.0, dt=DT, num_steps=STEPS)  # ~55 m at 1 m/s in 40.95 s
    assert float(r.arrival) > (STEPS - 1) * DT
    assert np.linalg.norm(r.velocity[-1]) > 0.5
    poly = reference.scene_to_ned(x)
    assert polyline_distance(np.asarray(r.position), poly).max() < 1e-3
    assert np.linalg.norm(np.asarray(r.position[-1]) - poly[-1]) > 10


def test_repeated_samples_do_not_change_the_reference():
    x = planned_path(1)[:SAMPLES - 3]                         # the same polyline, three
    at_end = np.concatenate([x, x[-1:], x[-1:], x[-1:]])       # repeated samples placed
    at_start = np.concatenate([x[:1], x[:1], x[:1], x])        # differently
    inside = np.concatenate([x[:40], x[39:40], x[39:40], x[40:90], x[89:90], x[90:]])
    r1 = fly(at_end, speed=3.0, accel=1.5, dt=DT, num_steps=STEPS)
    for dup in (at_start, inside):
        r2 = fly(dup, speed=3.0, accel=1.5, dt=DT, num_steps=STEPS)
        for u, w in zip(r1, r2):
            np.testing.assert_allclose(u, w, atol=1e-4)


def test_vertical_climb_holds_yaw():
    leg = np.linspace(0, 1, 43)[:, None]
    north = leg * np.array([[0.0, 10.0, 0.0]])                 # scene y = north
    up = np.array([[0.0, 10.0, 0.0]]) + leg * np.array([[0.0, 0.0, 5.0]])
    east = np.array([[0.0, 10.0, 5.0]]) + leg * np.array([[10.0, 0.0, 0.0]])
    x = np.concatenate([north, up[1:], east[1:], east[-1:]]).astype(np.float32)   # [128, 3]
    r = fly(x, speed=2.0, accel=1.0, dt=DT, num_steps=STEPS)
    yaw, p = np.asarray(r.yaw), np.asarray(r.position)
    assert all(np.all(np.isfinite(y)) for y in r)
    on_north = p[:, 0] < 9.5                                   # NED n
    on_east = p[:, 1] > 0.5                                    # NED e
    np.testing.assert_allclose(yaw[on_north], 0.0, atol=1e-6)
    np.testing.assert_allclose(yaw[on_east], np.pi / 2, atol=1e-6)
    assert np.all((yaw >= -1e-6) & (yaw <= np.pi / 2 + 1e-6)) and np.all(np.diff(yaw) >= -1e-6)
    assert np.all(np.isfinite(fly_grad(jnp.asarray(x))))
    # a wholly vertical path: yaw 0
    column = np.concatenate([np.zeros((SAMPLES, 2)), np.linspace(0, 5, SAMPLES)[:, None]], 1)
    r = fly(column.astype(np.float32), speed=2.0, accel=1.0, dt=DT, num_steps=STEPS)
    np.testing.assert_array_equal(r.yaw, 0.0)
    assert np.all(np.isfinite(fly_grad(jnp.asarray(column, jnp.float32))))


def test_point_path_stays_at_rest():
    x = np.tile(np.array([[1.0, 2.0, 3.0]], np.float32), (SAMPLES, 1))
    r = fly(x, speed=2.0, accel=1.0, dt=DT, num_steps=STEPS)
    assert float(r.arrival) == 0.0
    np.testing.assert_allclose(r.position, np.tile([[2.0, 1.0, -3.0]], (STEPS, 1)))
    for y in (r.velocity, r.acceleration, r.yaw):
        np.testing.assert_array_equal(y, 0.0)


# --------------------------------------------------------------------------- transforms


def test_vmap_equals_loop_over_paths_and_limits():
    xs = np.stack([planned_path(s) for s in range(3)])
    speeds = np.array([2.0, 3.0, 4.5], np.float32)
    accels = np.array([0.7, 1.5, 2.5], np.float32)
    batch = fly_batch(xs, speeds, accels)
    for i in range(3):
        one = fly(xs[i], speed=float(speeds[i]), accel=float(accels[i]), dt=DT, num_steps=STEPS)
        for u, w in zip(batch, one):
            np.testing.assert_allclose(u[i], w, rtol=1e-5, atol=1e-4)


def test_gradients_finite_with_repeated_samples():
    x = planned_path(2)
    cases = [x,
             np.concatenate([x[:1], x[:1], x[:-3], x[-2:-1]]),           # repeated ends
             np.concatenate([x[:10], x[9:10], x[9:10], x[10:-2]]),       # repeated middle
             np.tile(x[:1], (SAMPLES, 1))]                               # a point
    for c in cases:
        g = fly_grad(jnp.asarray(c))
        assert g.shape == c.shape and np.all(np.isfinite(g))
    assert np.abs(fly_grad(jnp.asarray(x))).max() > 0


def test_gradient_matches_finite_differences_float64():
    with jax.enable_x64(True):
        x = planned_path(4)[::8].astype(np.float64)            # 16 samples

        def outputs(s):  # arrival, a position and a velocity mid-flight
            r = reference.from_samples(s, speed=2.0, accel=1.0, dt=0.2, num_steps=64)
            return jnp.stack([r.arrival, r.position[40, 0], r.velocity[40, 1]])

        f, jac = jax.jit(outputs), jax.jit(jax.jacrev(outputs))
        g = np.asarray(jac(jnp.asarray(x)))                     # [3, 16, 3]
        rng = np.random.default_rng(0)
        for _ in range(3):
            d = rng.normal(size=x.shape)
            h = 1e-6
            fd = (np.asarray(f(jnp.asarray(x + h * d))) - np.asarray(f(jnp.asarray(x - h * d))))
            np.testing.assert_allclose(np.sum(g * d[None], axis=(1, 2)), fd / (2 * h),
                                       rtol=1e-5, atol=1e-8)


def test_float64():
    with jax.enable_x64(True):
        length, speed, accel = 10.0, 2.0, 1.0
        direction = np.array([1.0, 2.0, -2.0]) / 3.0
        x = np.linspace(0, length, 16)[:, None] * direction[None]
        r = reference.from_samples(x, speed=speed, accel=accel, dt=0.2, num_steps=64)
        assert all(y.dtype == jnp.float64 for y in r)
        t = np.arange(64) * 0.2
        s, v, _, total = trapezoid(t, length, speed, accel)
        u = reference.scene_to_ned(direction)[None]
        np.testing.assert_allclose(r.position, s[:, None] * u, atol=1e-12)
        np.testing.assert_allclose(r.velocity, v[:, None] * u, atol=1e-12)
        assert float(r.arrival) == pytest.approx(total, abs=1e-12)


# --------------------------------------------------------------------------- validation


GOOD = dict(speed=2.0, accel=1.0, dt=0.1, num_steps=10)
LINE = np.stack([np.linspace(0, 1, 5), np.zeros(5), np.zeros(5)], axis=1)


@pytest.mark.parametrize("name,value", [
    ("speed", 0.0), ("speed", -1.0), ("speed", np.nan), ("speed", np.inf), ("speed", "2"),
    ("speed", True), ("accel", 0.0), ("accel", np.nan), ("dt", 0.0), ("dt", -0.1),
    ("dt", np.inf), ("num_steps", 1), ("num_steps", 2.5), ("num_steps", True),
    ("num_steps", "10"), ("altitude", np.nan), ("altitude", np.zeros(2)),
    ("speed", np.ones(2)), ("dt", np.full((1,), 0.1))])
def test_invalid_parameters(name, value):
    with pytest.raises(ValueError, match=name):
        reference.from_samples(LINE, **{**GOOD, name: value})


@pytest.mark.parametrize("samples", [np.zeros((5, 4)), np.zeros((1, 3)), np.zeros(3),
                                     np.zeros((2, 5, 3)),
                                     np.where(np.arange(15).reshape(5, 3) == 4, np.nan, 0.0)])
def test_invalid_samples(samples):
    with pytest.raises(ValueError, match="samples"):
        reference.from_samples(samples, **GOOD)


def test_traced_limits_are_not_checked_but_work():
    sweep = jax.jit(jax.vmap(lambda v: reference.from_samples(
        LINE, speed=v, accel=1.0, dt=0.1, num_steps=40).arrival))
    speeds = jnp.asarray([0.25, 0.5, 1.0], jnp.float32)
    np.testing.assert_allclose(sweep(speeds),
                               [reference.minimum_time(1.0, float(v), 1.0) for v in speeds],
                               rtol=1e-6)
