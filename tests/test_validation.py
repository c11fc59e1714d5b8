"""twin.validation: every refusal names where the value came from and what is wrong."""
from dataclasses import dataclass
from typing import Any, Mapping

import pytest

from twin.validation import ConfigError, exact_keys, from_mapping, value, vector


def test_value_checks_kind_range_and_presence():
    d = {"a": 1, "b": True, "c": "x", "n": None, "f": float("nan")}
    assert value(d, "a", "f.yaml", float) == 1.0 and isinstance(value(d, "a", "f.yaml", float), float)
    assert value(d, "a", "f.yaml", int) == 1
    assert value(d, "z", "f.yaml", float, default=2.5) == 2.5
    assert value(d, "n", "f.yaml", float, none_ok=True) is None
    for key, kind, msg in (("b", float, "'b' must be a finite number"), ("b", int, "'b' must be an integer"),
                           ("f", float, "'f' must be a finite number"), ("a", str, "'a' must be a string"),
                           ("c", bool, "'c' must be true or false"), ("c", dict, "'c' must be a mapping"),
                           ("z", float, "missing key 'z'")):
        with pytest.raises(ConfigError, match=f"^f.yaml: {msg}"):
            value(d, key, "f.yaml", kind)
    with pytest.raises(ConfigError, match=r"f.yaml: 'a' = 1 is out of range \[2, None\]"):
        value(d, "a", "f.yaml", int, lo=2)


def test_vector_and_exact_keys():
    assert vector({"v": [1, 2, 3]}, "v", "w", 3) == (1.0, 2.0, 3.0)
    assert vector({}, "v", "w", 3, default=None) is None
    for bad in ([1, 2], [1, 2, float("inf")], "abc"):
        with pytest.raises(ConfigError, match="w: 'v' must be 3"):
            vector({"v": bad}, "v", "w", 3)
    exact_keys({"a": 1, "b": 2}, ["a"], "w", optional=["b"])
    with pytest.raises(ConfigError, match=r"w: unknown key\(s\) \['c'\]"):
        exact_keys({"a": 1, "c": 2}, ["a"], "w")
    with pytest.raises(ConfigError, match=r"w: missing key\(s\) \['a'\]"):
        exact_keys({}, ["a"], "w")


@dataclass(frozen=True)
class _Opts:
    name: str = "n"
    timeout: float = 0.2
    limit: float | None = None
    on: bool = False
    extra: Mapping[str, Any] | None = None

    def __post_init__(self):
        if self.limit is not None and self.limit > 100:
            raise ConfigError(f"limit is a percentage, got {self.limit}")


def test_from_mapping_builds_checks_and_names_the_place():
    o = from_mapping(_Opts, {"timeout": 1, "limit": None, "on": True, "extra": {"k": 1}}, "real.yaml: driver")
    assert o == _Opts(timeout=1.0, on=True, extra={"k": 1}) and isinstance(o.timeout, float)
    cases = (({"tiemout": 1}, r"unknown options \['tiemout'\] for the test driver; known are"),
             ({"timeout": "1"}, "'timeout' must be a finite number"),
             ({"timeout": -1}, "'timeout' must be a positive number"),
             ({"on": 1}, "'on' must be true or false"),
             ({"extra": [1]}, "'extra' must be a mapping"),
             ({"limit": 120}, "limit is a percentage, got 120"))
    for d, msg in cases:
        with pytest.raises(ConfigError, match=f"^real.yaml: driver: {msg}"):
            from_mapping(_Opts, d, "real.yaml: driver", owner="the test driver", positive=("timeout",))
