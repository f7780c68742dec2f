"""Calibrated classes: the [calibration] ensemble parses, round-trips, and instances draw from it."""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest

from cutlab.calibrate.toml import object_text
from cutlab.config import ConfigError
from cutlab.errors import InputError
from cutlab.rig.config import RigConfig, rig_config
from cutlab.rig.controllers import make_controller
from cutlab.rig.objects import Calibration, builtin_objects, load_objects_file, sample_instance, scaled_class
from cutlab.rig.runner import run_trial

MEMBERS = ((0.0, 0.0, 0.0, 0.0), (np.log(2.0), 0.0, np.log(0.5), 0.0), (0.0, np.log(3.0), 0.0, 0.0))


def _calibrated():
    cls = builtin_objects()["zucchini"]
    names = ("toughness.flesh", "face_pressure", "kinetic_friction", "viscosity")
    assert set(names) <= set(cls.material_parameters())
    return dataclasses.replace(cls, calibration=Calibration(names, MEMBERS, "test ensemble"))


def test_the_ensemble_round_trips_through_toml(tmp_path):
    cls = _calibrated()
    path = tmp_path / "zucchini.toml"
    path.write_text(object_text(cls, ["a test class"]), encoding="utf-8")
    (back,) = load_objects_file(path)
    assert back.calibration == cls.calibration
    assert dataclasses.replace(back, source_file="") == dataclasses.replace(cls, source_file="")


def test_calibrated_instances_take_one_member_and_jittered_ones_do_not():
    cls = _calibrated()
    seen = set()
    for seed in range(40):
        inst = sample_instance(cls, np.random.default_rng(seed), seed, draw="calibrated")
        k = int(inst.factors["calibration_member"])
        seen.add(k)
        member = scaled_class(cls, MEMBERS[k], cls.calibration.parameters)
        # The material is exactly the member's (no log-normal jitter on top); shape still varies.
        assert [dataclasses.replace(a, source="") for a in inst.object_class.layers] == \
            [dataclasses.replace(b, source="") for b in member.layers]
        assert inst.object_class.calibration is None
    assert seen == {0, 1, 2}  # uniform over three members: all drawn in 40 seeds
    jittered = sample_instance(cls, np.random.default_rng(0), 0)
    assert "calibration_member" not in jittered.factors
    flesh = next(layer for layer in jittered.object_class.layers if layer.name == "flesh")
    assert flesh.toughness != next(la for la in cls.layers if la.name == "flesh").toughness


def test_a_class_without_an_ensemble_is_jittered_under_either_draw():
    cls = builtin_objects()["cake"]
    a = sample_instance(cls, np.random.default_rng(3), 3, draw="calibrated")
    b = sample_instance(cls, np.random.default_rng(3), 3, draw="jitter")
    assert a == b


def test_bad_ensembles_and_draws_are_rejected_with_the_field(tmp_path):
    text = object_text(_calibrated(), [])
    for old, new, field in (('"face_pressure"', '"colour"', "calibration.parameters"),
                            ("[0.0, 0.0, 0.0, 0.0],", "[0.0, 0.0],", "calibration.samples[0]"),
                            ("[0.0, 0.0, 0.0, 0.0],", "[0.0, 0.0, 0.0, 99.0],", "calibration.samples[0]")):
        path = tmp_path / "bad.toml"
        path.write_text(text.replace(old, new, 1), encoding="utf-8")
        with pytest.raises(InputError, match=re.escape(f"bad.toml: field '{field}'")):
            load_objects_file(path)
    with pytest.raises(ConfigError, match=re.escape("rig.instance_draw")):
        rig_config({"instance_draw": "posterior"})
    with pytest.raises(InputError, match="instance draw"):
        sample_instance(_calibrated(), np.random.default_rng(0), 0, draw="posterior")


def test_a_trial_on_the_calibrated_draw_records_its_member():
    config = dataclasses.replace(RigConfig(), time_limit=0.5, instance_draw="calibrated")
    res = run_trial(_calibrated(), make_controller("fixed"), 5, config)
    inst = res.record.metadata["object_instance"]
    k = int(inst["factors"]["calibration_member"])
    assert 0 <= k < len(MEMBERS) and "calibration" not in inst["instance"]
    assert res.record.metadata["rig"]["instance_draw"] == "calibrated"
