"""Speed of batched closed-loop quadrotor rollouts (section 5.3) and of their gradient.

    python benchmarks/rollout.py [--rollouts 50] [--seconds 20] [--rate 500] [--repeats 5]
                                 [--vehicle crazyflie|outdoor] [--dtype float32|float64]
                                 [--unroll 1]

``--rollouts`` rollouts of ``--seconds`` s at ``--rate`` Hz (default 50 x 10,000 steps),
``vmap``-ed, each along its own figure eight (sizes 3 to 5 m, periods 12 to 9 s: top speeds
of about 2.2 to 4.9 m/s, starting at rest; ``jiwoa.dynamics.figure_eight_reference``). For
``checkpoint`` off and on:

* forward: the full :class:`jiwoa.dynamics.Flight` of every rollout;
* loss: the mean RMS tracking error (forward only, what the gradient differentiates);
* gradient: ``jax.grad`` of that loss with respect to every field of the Gains.

Each is compiled ahead of time (compile seconds printed apart) and run once to warm up;
then ``--repeats`` rounds each run the three once, with ``block_until_ready``, so that a
change of load on the shared machine hits all three alike. Printed: the medians of wall and
process CPU seconds, and the median of the per-round ratios gradient / forward (with their
range). Targets (issue): forward < 2 s, gradient < 5x the forward. The last line compares
the two gradients. ``rollout``'s default is ``checkpoint=True``.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

from jiwoa import compilation, report
from jiwoa import dynamics as dyn


def references(num_rollouts: int, num_steps: int, dt: float, dtype):
    sizes = np.linspace(3.0, 5.0, num_rollouts)
    periods = np.linspace(9.0, 12.0, num_rollouts)[::-1]
    refs = [dyn.figure_eight_reference((0.0, 0.0, -2.0), float(s), float(p), num_steps, dt,
                                       dtype=dtype) for s, p in zip(sizes, periods)]
    return jax.tree_util.tree_map(lambda *x: jnp.stack(x), *refs)


def compiled(fn, args):
    """Lower, compile (XLA's default level, "full") and time ``fn`` for ``args``."""
    c, info = compilation.Program(fn).compile(compilation.FULL_LEVEL, *args)
    out = jax.block_until_ready(c(*args))  # warm-up
    return c, info.seconds, out


def interleaved(calls, repeats):
    """Time each compiled call once per round, ``repeats`` rounds, so a change of load on
    the shared machine hits every call alike; returns per-call lists of wall and CPU s."""
    wall = [[] for _ in calls]
    cpu = [[] for _ in calls]
    for _ in range(repeats):
        for i, (fn, args) in enumerate(calls):
            start, start_cpu = time.perf_counter(), time.process_time()
            jax.block_until_ready(fn(*args))
            wall[i].append(time.perf_counter() - start)
            cpu[i].append(time.process_time() - start_cpu)
    return np.asarray(wall), np.asarray(cpu)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rollouts", type=int, default=50)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--rate", type=float, default=500.0)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--vehicle", default="crazyflie", choices=("crazyflie", "outdoor"))
    ap.add_argument("--dtype", default="float32", choices=("float32", "float64"))
    ap.add_argument("--unroll", type=int, default=1)
    args = ap.parse_args()
    env = report.environment()
    print(f"jax {env['jax']}, jaxlib {env['jaxlib']}, {env['device']}, dtype {args.dtype}, "
          f"platform {env['platform']}")
    with jax.enable_x64(args.dtype == "float64"):
        dt = 1.0 / args.rate
        num_steps = int(round(args.seconds * args.rate))
        dtype = jnp.dtype(args.dtype)
        vehicle = getattr(dyn, args.vehicle)()
        gains = dyn.Gains()
        refs = references(args.rollouts, num_steps, dt, dtype)
        print(f"{args.rollouts} rollouts x {num_steps} steps ({args.seconds:g} s at "
              f"{args.rate:g} Hz), {args.vehicle}, unroll {args.unroll}")
        grads = []
        for checkpoint in (False, True):
            def fly(gains, refs):
                return jax.vmap(lambda r: dyn.rollout(
                    vehicle, gains, r, dt=dt, checkpoint=checkpoint, unroll=args.unroll))(refs)

            def loss(gains, refs):
                flights = fly(gains, refs)
                errors = jax.vmap(dyn.tracking_error)(flights, refs)
                return jnp.mean(errors.rms)

            f_c, c_f, flights = compiled(fly, (gains, refs))
            l_c, c_l, value = compiled(loss, (gains, refs))
            g_c, c_g, grad = compiled(jax.grad(loss), (gains, refs))
            wall, cpu = interleaved([(f_c, (gains, refs)), (l_c, (gains, refs)),
                                     (g_c, (gains, refs))], args.repeats)
            (t_f, t_l, t_g), (u_f, u_l, u_g) = np.median(wall, 1), np.median(cpu, 1)
            ratio, ratio_cpu = np.median(wall[2] / wall[0]), np.median(cpu[2] / cpu[0])
            ratio_l = np.median(wall[2] / wall[1])
            finite = all(bool(jnp.isfinite(g)) for g in grad)
            grads.append(np.asarray(grad, dtype=np.float64))
            print(f"checkpoint={checkpoint!s:5}  forward {t_f:6.3f} s (cpu {u_f:6.3f}, compile "
                  f"{c_f:4.1f})  loss {t_l:6.3f} s (cpu {u_l:6.3f}, compile {c_l:4.1f})  "
                  f"gradient {t_g:6.3f} s (cpu {u_g:6.3f}, compile {c_g:4.1f})")
            print(f"    gradient / forward {ratio:4.1f}x (cpu {ratio_cpu:4.1f}x; median of "
                  f"the {args.repeats} per-round ratios, range {np.min(wall[2] / wall[0]):.1f}"
                  f"-{np.max(wall[2] / wall[0]):.1f}x), / loss {ratio_l:4.1f}x; target < 5x: "
                  f"{'met' if ratio < 5 else 'NOT met'}")
            print(f"    mean RMS {float(value):.3f} m, gradient finite {finite}, max tilt "
                  f"{np.degrees(float(flights.tilt.max())):.1f} deg")
        a, b = grads
        print(f"checkpoint on vs off: max |difference| of the gradients "
              f"{np.max(np.abs(a - b)):.2e} (largest component {np.max(np.abs(a)):.2e}); "
              f"loss / forward time: the loss skips writing the traces")


if __name__ == "__main__":
    main()
