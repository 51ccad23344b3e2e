"""The trial axis over several devices (jiwoa.sharding): 4 host CPU devices in a subprocess
(XLA_FLAGS=--xla_force_host_platform_device_count=4) give the same numbers as 1 device, for a
trial count that does not divide evenly, through run_trials, a study arm with stacked
problems, a parameter sweep and the path planner."""

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from jiwoa import sharding

SCRIPT = textwrap.dedent("""
    import json, sys
    import jax, numpy as np
    import jiwoa
    from jiwoa import algorithms, core, problems, sharding
    from jiwoa.keys import sharded_trial_keys
    from jiwoa.experiments.study import Arm, run_arm
    from jiwoa.experiments.sweeps import sweep_param
    from jiwoa.uav import planning
    from jiwoa.uav.scene import parse_scene

    assert jax.device_count() == 4, jax.devices()
    out = {}
    devices = {"one": jax.devices()[:1], "four": jax.devices()}
    keys = sharded_trial_keys(0, 7)
    out["padded"] = int(keys.shape[0])
    out["key_devices"] = len(keys.sharding.device_set)
    opt, params = algorithms.get("iwoa").build(8, 15)
    for label, devs in devices.items():
        state, trace = jiwoa.run_trials(opt, 3, problems.get("F2"), params, num_trials=7,
                                        devices=devs)
        out[label + "_run_trials"] = np.asarray(trace.curve).tolist()
        out[label + "_shape"] = list(np.shape(state.best_position))
    scene = parse_scene({"kind": "2d", "lower": [0, 0], "upper": [10, 10], "start": [1, 1],
                         "goal": [9, 9],
                         "obstacles": [{"shape": "circle", "center": [5, 5], "radius": 1.5}]})
    for label, count in (("one", "1"), ("four", "4")):
        import os
        os.environ["JIWOA_DEVICES"] = count
        cells = run_arm(Arm("WOA", "woa"), ("F1", "F2", "F5s"), num_trials=5, num_steps=10,
                        population_size=6, seed=1)
        out[label + "_arm"] = [c.final.tolist() for c in cells]
        out[label + "_sweep"] = sweep_param(Arm("IWOA", "iwoa"), "F8", "p_alpha", [0.2, 0.7],
                                            num_trials=3, num_steps=10, population_size=6,
                                            seed=2).tolist()
        plan = planning.plan("iwoa", scene, population_size=8, num_steps=10, num_trials=5,
                             seed=4, config=planning.PathConfig(num_waypoints=3,
                                                                 num_samples=16))
        out[label + "_plan"] = np.asarray(plan.terms.cost).tolist()
    print("RESULT" + json.dumps(out))
""")


@pytest.fixture(scope="module")
def four_devices():
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4",
               JAX_PLATFORMS="cpu")
    env.pop("JIWOA_DEVICES", None)
    proc = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    line = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT")][-1]
    return json.loads(line[len("RESULT"):])


def test_keys_are_padded_and_spread_over_every_device(four_devices):
    assert four_devices["padded"] == 8 and four_devices["key_devices"] == 4
    assert four_devices["four_shape"] == [7, 30]   # F2 is 30-D; the padding trial is dropped


@pytest.mark.parametrize("what", ["run_trials", "arm", "sweep", "plan"])
def test_one_and_four_devices_agree(four_devices, what):
    one, four = (np.asarray(four_devices[f"{n}_{what}"], dtype=np.float64)
                 for n in ("one", "four"))
    assert one.shape == four.shape
    np.testing.assert_allclose(four, one, rtol=1e-6, atol=0)


def test_padded_count_and_device_limit(monkeypatch):
    assert [sharding.padded_count(n, 4) for n in (1, 4, 5, 8, 9)] == [4, 4, 8, 8, 12]
    monkeypatch.setenv("JIWOA_DEVICES", "0")
    with pytest.raises(ValueError, match="JIWOA_DEVICES"):
        sharding.trial_devices()
    monkeypatch.setenv("JIWOA_DEVICES", "two")
    with pytest.raises(ValueError, match="JIWOA_DEVICES"):
        sharding.trial_devices()
    with pytest.raises(ValueError, match="devices"):
        sharding.trial_devices([])
