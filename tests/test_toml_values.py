"""One rule for the numbers of experiment and plan files: a float must be finite (TOML's inf
and nan are rejected, naming the key); errors name the key, the type and the range."""

import pytest

from jiwoa.experiments.config import ConfigError, load_config
from jiwoa.experiments.plan import PlanConfigError, load_plan
from jiwoa.experiments.toml_values import check_value, expected, value_ok

EXPERIMENT = 'functions = ["F8"]\nalgorithms = ["woa"]\n'
SCENE = ('\n[scene]\nkind = "2d"\nlower = [0.0, 0.0]\nupper = [20.0, 12.0]\n'
         'start = [1.0, 6.0]\ngoal = [13.0, 6.0]\n')
NON_FINITE = ["inf", "-inf", "+inf", "nan", "-nan"]


def test_value_ok_one_rule():
    assert value_ok(1, int) and not value_ok(True, int) and not value_ok(1.0, int)
    assert value_ok(1, float) and value_ok(2.5, float) and not value_ok(False, float)
    for bad in (float("inf"), float("-inf"), float("nan"), 10**400, "1.0", None):
        assert not value_ok(bad, float), bad
    assert value_ok("x", str) and not value_ok(1, str) and value_ok(True, bool)


def test_check_value_names_the_key_type_and_range():
    assert check_value(3, float, "k", where="f.toml", error=ValueError) == 3.0
    assert isinstance(check_value(3, float, "k", where="f.toml", error=ValueError), float)
    with pytest.raises(ConfigError, match=r"^f\.toml: key 'k' must be a int in \[1, 9\]; "
                                          r"got str '3'$"):
        check_value("3", int, "k", where="f.toml", error=ConfigError, low=1, high=9)
    with pytest.raises(ConfigError, match=r"^f\.toml: key 'k' must be in \[1, 9\]; got 0$"):
        check_value(0, int, "k", where="f.toml", error=ConfigError, low=1, high=9)
    with pytest.raises(ConfigError, match=r"key 'k' must be >= 0\.5; got -1\.0"):
        check_value(-1, float, "k", where="f.toml", error=ConfigError, low=0.5)
    with pytest.raises(ConfigError, match=r"key 'k' must be a finite float; got float inf"):
        check_value(float("inf"), float, "k", where="f.toml", error=ConfigError)
    assert expected(float, high=2) == "a finite float <= 2"


@pytest.mark.parametrize("value", NON_FINITE)
def test_experiment_file_rejects_inf_and_nan_naming_the_key(tmp_path, value):
    path = tmp_path / "exp.toml"
    path.write_text(EXPERIMENT + f"success_threshold = {value}\n")
    with pytest.raises(ConfigError, match=r"exp\.toml: key 'success_threshold' must be a "
                                          r"finite float; got float [-+]?(inf|nan)"):
        load_config(path)
    path.write_text(EXPERIMENT + "success_threshold = 1e-6\n")
    assert load_config(path).success_threshold == 1e-6


@pytest.mark.parametrize("value", NON_FINITE)
@pytest.mark.parametrize("text,key", [
    ("astar_cell = {}\n", "astar_cell"),
    ("astar_margin = {}\n", "astar_margin"),
    ("\n[cost]\nd_min = {}\n", "cost.d_min"),
    ("\n[cost]\nmax_turn_deg = {}\n", "cost.max_turn_deg"),
    ("\n[flight]\nspeed = {}\n", "flight.speed"),
])
def test_plan_file_rejects_inf_and_nan_naming_the_key(tmp_path, text, key, value):
    path = tmp_path / "plan.toml"
    path.write_text(text.format(value) + SCENE)
    with pytest.raises(PlanConfigError, match=rf"plan\.toml: key '{key}' must be a finite "
                                              r"float; got float [-+]?(inf|nan)"):
        load_plan(path)
    path.write_text(text.format("1.5") + SCENE)
    load_plan(path)


@pytest.mark.parametrize("value", NON_FINITE)
def test_plan_file_rejects_inf_and_nan_payloads(tmp_path, value):
    path = tmp_path / "plan.toml"
    path.write_text(f"\n[flight]\npayloads = [0.0, {value}]\n" + SCENE)
    with pytest.raises(PlanConfigError, match=r"key 'flight\.payloads' must be a non-empty "
                                              r"list of masses"):
        load_plan(path)
