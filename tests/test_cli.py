"""`jiwoa reproduce` end to end on a small subset (a real run, real files)."""

import json
import subprocess
import sys

import pytest


def test_reproduce_quick_subset_writes_a_real_report(tmp_path):
    out = tmp_path / "res"
    cmd = [sys.executable, "-m", "jiwoa.cli", "reproduce", "--quick", "--out", str(out),
           "--functions", "F8", "--shifted", "F1s", "--trials", "6", "--steps", "60", "--no-plans",
           "--no-bbob"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    text = (out / "REPORT.md").read_text()
    for section in ("## table42 (folder `table42/`)", "## table41 (folder `table41/`)",
                    "## shifted (folder `shifted/`)", "## P_alpha sweep"):
        assert section in text
    assert "#### F8" in text and "#### F1s" in text and "Table 4.1: inertia-weight" in text
    assert "](table42/convergence.png)" in text
    data = json.loads((out / "results.json").read_text())
    assert set(data["experiments"]) == {"table42", "table41", "shifted", "coefficients"}
    sub = json.loads((out / "table42" / "results.json").read_text())
    assert sub["config"]["num_trials"] == 6 and sub["config"]["dtype"] == "float64"
    cells = {(c["arm"], c["problem"]) for c in sub["cells"]}
    assert cells == {(a, "F8") for a in ("pso", "ga", "astar", "woa", "abc", "aco", "iwoa")}
    iwoa = next(c for c in sub["cells"] if c["arm"] == "iwoa")
    assert len(iwoa["final"]) == 6 and len(iwoa["error_curve_quartiles"]["median"]) == 61
    for folder in ("table42", "table41", "shifted"):
        for name in json.loads((out / folder / "results.json").read_text())["figures"]:
            assert (out / folder / name).stat().st_size > 1000
    assert (out / "p_alpha_sweep.png").stat().st_size > 1000
    assert not [p for p in out.rglob(".*")]  # no temporary files left behind


@pytest.mark.parametrize("args,match", [
    (["reproduce", "--functions", "F10"], "unknown function 'F10'"),
    (["reproduce", "--trials", "0"], "positive integer"),
    (["bench"], "the following arguments are required: --config, --out"),
    (["plan"], "the following arguments are required: --config, --out"),
    (["frobnicate"], "invalid choice"),
])
def test_cli_rejects_bad_arguments(args, match):
    proc = subprocess.run([sys.executable, "-m", "jiwoa.cli", *args], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 2
    assert match in proc.stderr
