"""Dotted keys: ``flatten`` is ``nest``'s inverse; ``differing`` names the keys whose values differ."""

from __future__ import annotations

from cutlab.config import differing, flatten, nest


def test_flatten_inverts_nest():
    flat = {"robot.force_limit": 25, "robot.servo.kp": 2.0, "time_limit": 30.0, "objects": ["a", "b"]}
    assert flatten(nest(flat)) == flat
    assert flatten({"a": {"b": 1}}, "x") == {"x.a.b": 1}
    assert flatten(3, "k") == {"k": 3}


def test_differing_keys_only_with_none_for_a_missing_one():
    a, b = {"x": 1, "y": [1, 2], "z": 0}, {"x": 1, "y": [1, 3], "w": 5}
    assert differing([a, b]) == {"w": [None, 5], "y": [[1, 2], [1, 3]], "z": [0, None]}
    assert differing([a, a]) == {} and differing([]) == {}
