"""Immutable values (values.py): read-only arrays, frozen mappings, stable fingerprints,
equality and hashing by content."""

from __future__ import annotations

import dataclasses
import os
import pickle
import subprocess
import sys

import numpy as np
import pytest
import yaml
from factories import small_dict, write_text

import pursuit_nlp as pn
from pursuit_nlp.values import FrozenDict, fingerprint, freeze, frozen_array, thaw


def test_frozen_array_is_a_read_only_float_copy() -> None:
    source = [[1, 2], [3, 4]]
    a = frozen_array(source)
    assert a.dtype == float and not a.flags.writeable
    with pytest.raises(ValueError, match="read-only"):
        a[0, 0] = 5.0
    b = np.ones(2)
    c = frozen_array(b)
    b[0] = 7.0
    assert c[0] == 1.0  # a copy, not a view


def test_freeze_and_thaw_are_inverse() -> None:
    plain = {"a": [1, {"b": [2.0, "x"]}], "c": {"d": None}}
    frozen = freeze(plain)
    assert isinstance(frozen, FrozenDict) and isinstance(frozen["a"], tuple)
    assert isinstance(frozen["a"][1], FrozenDict)
    with pytest.raises(TypeError):
        frozen["c"] = 1  # type: ignore[index]
    with pytest.raises(AttributeError):
        frozen._data = {}  # type: ignore[misc]
    back = thaw(frozen)
    assert back == plain and type(back) is dict and type(back["a"]) is list
    plain["a"][1]["b"].append(3)  # the frozen value does not follow the original
    assert frozen["a"][1]["b"] == (2.0, "x")


def test_fingerprint_tells_types_and_values_apart() -> None:
    digests = {
        fingerprint(x) for x in (1, 1.0, True, "1", None, 0.0, -0.0, [1], {"1": 1}, np.array([1.0]))
    }
    assert len(digests) == 10
    assert fingerprint(np.array([1.0, 2.0])) != fingerprint(np.array([1.0, 2.0], np.float32))
    assert fingerprint(np.zeros(2)) != fingerprint(np.zeros((1, 2)))
    assert fingerprint(float("nan")) == fingerprint(float("nan"))
    # the order of a mapping's keys does not matter; a list and a tuple are one sequence
    assert fingerprint({"a": 1, "b": 2}) == fingerprint({"b": 2, "a": 1})
    assert fingerprint({"a": 1}) == fingerprint(FrozenDict({"a": 1}))
    assert fingerprint([1, 2]) == fingerprint((1, 2)) != fingerprint((2, 1))
    assert fingerprint(1, 2) != fingerprint(2, 1)
    assert len(fingerprint(1)) == 64


def test_a_frozen_dict_pickles_and_compares_by_content() -> None:
    """Worker processes and Dask get scenarios by pickle: a frozen mapping must survive it."""
    frozen = freeze({"ipopt.tol": 1e-7, "qpsol_options": {"print_iter": False}})
    back = pickle.loads(pickle.dumps(frozen))
    assert back == frozen and isinstance(back, FrozenDict) and hash(back) == hash(frozen)
    assert back == {"ipopt.tol": 1e-7, "qpsol_options": FrozenDict({"print_iter": False})}
    assert FrozenDict() == {} and len(FrozenDict({"a": 1})) == 1


def test_a_scenario_survives_pickling() -> None:
    sc = pn.load_scenario(small_dict(planner={"options": {"ipopt.tol": 1e-7}}))
    back = pickle.loads(pickle.dumps(sc))
    assert back == sc and back.fingerprint == sc.fingerprint
    assert back.planner.options == {"ipopt.tol": 1e-7}


def test_fingerprint_refuses_what_it_cannot_encode() -> None:
    with pytest.raises(TypeError, match="cannot fingerprint a object"):
        fingerprint(object())


def test_scenarios_are_equal_by_content(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """The same content read from a dict and from a file is one value (the source is not
    part of it); any other content is another."""
    a = pn.load_scenario(small_dict())
    b = pn.load_scenario(write_text(tmp_path, yaml.safe_dump(small_dict()), "other.yaml"))
    assert a.source is None and b.source is not None
    assert a == b and hash(a) == hash(b) and a.fingerprint == b.fingerprint
    assert len({a, b}) == 1
    c = dataclasses.replace(a, seed=1)
    d = pn.load_scenario(small_dict(steps=5))
    assert c != a and d != a and len({a, c, d}) == 3
    assert a.region == b.region and a.region != a.dynamics
    assert (a == 3) is False
    # inside other parts, a value counts by its content (its own kept digest)
    assert fingerprint(a.region, 2, [a.dynamics]) == fingerprint(b.region, 2, [b.dynamics])
    wider = dataclasses.replace(a.region, upper=a.region.upper + 1.0)
    assert fingerprint(a.region, 2) != fingerprint(wider, 2)
    assert fingerprint([a.region]) != fingerprint([wider]) and a.region != wider
    assert fingerprint(c, 2) != fingerprint(a, 2) and fingerprint(a, 2) != fingerprint(a, 3)


def test_fingerprints_are_the_same_in_another_process(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """Another interpreter with another hash seed gives the same digest (``hash`` would not)."""
    path = write_text(tmp_path, yaml.safe_dump(small_dict()))
    code = "import sys, pursuit_nlp as pn; print(pn.load_scenario(sys.argv[1]).fingerprint)"
    out = subprocess.run(
        [sys.executable, "-c", code, str(path)],
        env={**os.environ, "PYTHONHASHSEED": "4321"},
        capture_output=True,
        text=True,
        check=True,
        timeout=120,
    )
    assert out.stdout.strip() == pn.load_scenario(small_dict()).fingerprint
