"""The one ``key.sub=value`` override syntax (scenarios and hyperparameters alike)."""
from __future__ import annotations

import pytest

from kgrl_drake.overrides import OverrideError, merge, parse_overrides


def test_parse_overrides_nests_dotted_keys_and_parses_yaml_values():
    assert parse_overrides(["a.b=1", "a.c=[1, 2]", "d=null", "e=1.0e-3", "f=text",
                            "g={x: 1}", "h="]) == {
        "a": {"b": 1, "c": [1, 2]}, "d": None, "e": 1e-3, "f": "text", "g": {"x": 1}, "h": None}
    assert parse_overrides([]) == {} and parse_overrides(None) == {}


def test_yaml_1_1_floats_without_a_dot_are_numbers():
    # PyYAML reads 5e-4 as a string; the override means the number.
    assert parse_overrides(["learning_rate=5e-4", "ent_coef=auto_0.5", "n=[1e-3, x]"]) == {
        "learning_rate": 5e-4, "ent_coef": "auto_0.5", "n": [1e-3, "x"]}


def test_a_mapping_takes_dotted_keys_too():
    assert parse_overrides({"goal.tolerance": 0.05, "walls": [], "kmp": {"h": 10}}) == {
        "goal": {"tolerance": 0.05}, "walls": [], "kmp": {"h": 10}}


@pytest.mark.parametrize("items, message", [
    (["a"], "override 'a': expected key.sub=value"),
    (["=1"], "override '=1': expected key.sub=value"),
    (["a..b=1"], "override 'a..b=1': expected key.sub=value"),
    (["a=1", "a.b=2"], "override a.b: a is already set to a value"),
    (["a.b=2", "a=1"], "override a: already set through its sub-keys"),
    (["a.b=2", "a={c: 3}"], "override a: already set through its sub-keys"),
    (["a=[1,"], "override a: value '[1,' is not YAML"),
    ("a=1", "overrides: expected a list of key=value strings"),
])
def test_bad_override_strings_name_the_key_in_one_line(items, message):
    with pytest.raises(OverrideError) as err:
        parse_overrides(items)
    assert str(err.value).startswith(message) and "\n" not in str(err.value)


def test_merge_is_deep_and_leaves_its_inputs_alone():
    base = {"policy_kwargs": {"net_arch": [8], "n_quantiles": 5}, "gamma": 0.99}
    out = merge(base, {"policy_kwargs": {"net_arch": [4, 4]}, "gamma": 0.9})
    assert out == {"policy_kwargs": {"net_arch": [4, 4], "n_quantiles": 5}, "gamma": 0.9}
    assert base["policy_kwargs"]["net_arch"] == [8]


def test_numeric_strings_become_numbers_and_whole_ones_ints():
    """A quoted "256" in a hyperparams file was read as 256.0 and refused as a batch size."""
    from kgrl_drake.overrides import coerce_numbers

    assert coerce_numbers({"batch_size": "256", "lr": "1e-3", "n": "-3", "name": "abc",
                           "x": "1.0"}) == {"batch_size": 256, "lr": 1e-3, "n": -3,
                                            "name": "abc", "x": 1.0}
    assert isinstance(coerce_numbers("256"), int) and isinstance(coerce_numbers("1.0"), float)


def test_a_key_given_twice_is_refused():
    """The last one silently won; a repeated key in a YAML file is refused too."""
    with pytest.raises(OverrideError, match=r"^override batch_size: given twice \(128 and 64\)"):
        parse_overrides(["batch_size=128", "batch_size=64"])
    with pytest.raises(OverrideError, match=r"^override a\.b: given twice"):
        parse_overrides(["a.b=1", "a.c=2", "a.b=3"])
