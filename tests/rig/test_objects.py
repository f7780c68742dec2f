"""Object classes as data: the built-ins, the schema's validation and instance jitter."""

from __future__ import annotations

import numpy as np
import pytest

from cutlab.errors import InputError
from cutlab.rig.objects import (
    BUILTIN_NAMES,
    MATERIAL_FIELDS,
    ORIGINS,
    builtin_objects,
    load_objects_file,
    parse_object,
    sample_instance,
)

GOOD = """
name = "apple"
description = "a test apple"
[shape]
kind = "circle"
width = 0.07
height = 0.07
[[layers]]
name = "skin"
rho_inner = 0.95
toughness = 500.0
indentation_stiffness = 3e6
face_pressure = 1000.0
static_friction = 0.4
kinetic_friction = 0.3
[[layers]]
name = "flesh"
rho_inner = 0.0
toughness = 250.0
indentation_stiffness = 3e6
face_pressure = 1000.0
static_friction = 0.4
kinetic_friction = 0.3
"""


def test_ten_builtin_classes_load_with_their_character():
    objs = builtin_objects()
    assert tuple(objs) == BUILTIN_NAMES
    for name in ("bell_pepper", "red_pepper"):
        assert objs[name].layers[-1].hollow  # peppers are hollow
    carrot = objs["carrot"]
    assert carrot.layers[-1].toughness > 10 * carrot.layers[-2].toughness  # a hard core
    assert objs["cheese"].layers[0].viscosity > 5 * objs["cucumber"].layers[0].viscosity
    assert objs["cake"].layers[-1].toughness < objs["cucumber"].layers[1].toughness
    assert objs["potato"].layers[-1].dwell_stiction > 0  # grips the blade
    for name in ("lemon", "banana"):  # tough peels over soft flesh
        assert objs[name].layers[0].toughness > 3 * objs[name].layers[-1].toughness
    for obj in objs.values():
        for layer in obj.layers:
            assert layer.source, f"{obj.name}.{layer.name} has no source"


def test_user_file_loads(tmp_path):
    f = tmp_path / "apple.toml"
    f.write_text(GOOD)
    (obj,) = load_objects_file(f)
    assert obj.name == "apple" and [layer.name for layer in obj.layers] == ["skin", "flesh"]


def _drop_last_fields(text: str) -> str:
    return text.rsplit("face_pressure", 1)[0]  # the last layer loses its friction fields


@pytest.mark.parametrize(("edit", "field"), [
    (("kind = \"circle\"", "kind = \"star\""), "shape.kind"),
    (("width = 0.07", "width = \"wide\""), "shape.width"),
    (("height = 0.07", "height = 0.05"), "shape.height"),  # circle needs height == width
    (("toughness = 250.0", "toughness = -1.0"), "layers[1].toughness"),
    (("kinetic_friction = 0.3\n[[layers]]", "kinetic_friction = 0.9\n[[layers]]"),
     "layers[0].kinetic_friction"),
    (("rho_inner = 0.0", "rho_inner = 0.2"), "layers[1].rho_inner"),
    (_drop_last_fields, "layers[1].face_pressure"),
    (("name = \"skin\"", "name = \"skin\"\ncolour = \"red\""), "layers[0].colour"),
    (("name = \"flesh\"", "name = \"flesh\"\norigin = { toughness = \"folklore\" }"),
     "layers[1].origin.toughness"),
    (("name = \"flesh\"", "name = \"flesh\"\norigin = { sharpness = \"measured\" }"),
     "layers[1].origin.sharpness"),
    (("name = \"flesh\"", "name = \"flesh\"\norigin = \"measured\""), "layers[1].origin"),
    (("name = \"flesh\"", "name = \"flesh\"\norigin = { viscosity = [\"measured\"] }"),
     "layers[1].origin.viscosity"),
])
def test_malformed_file_names_the_file_and_the_field(tmp_path, edit, field):
    text = edit(GOOD) if callable(edit) else GOOD.replace(edit[0], edit[1], 1)
    assert text != GOOD
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(InputError) as err:
        load_objects_file(f)
    msg = str(err.value)
    assert str(f) in msg and f"'{field}" in msg


def test_not_toml_and_missing_file(tmp_path):
    f = tmp_path / "x.toml"
    f.write_text("name = [unclosed")
    with pytest.raises(InputError, match="not valid TOML"):
        load_objects_file(f)
    with pytest.raises(InputError, match="no such file"):
        load_objects_file(tmp_path / "missing.toml")


def test_instances_vary_by_seed_and_repeat_for_the_same_seed():
    cls = builtin_objects()["bell_pepper"]
    a = sample_instance(cls, np.random.default_rng(5), 5)
    b = sample_instance(cls, np.random.default_rng(5), 5)
    c = sample_instance(cls, np.random.default_rng(6), 6)
    assert a == b
    assert a.object_class.shape != c.object_class.shape and a.y_offset != c.y_offset
    for layer in a.object_class.layers:
        assert layer.static_friction >= layer.kinetic_friction
    # The recorded instance reads back to the same class (less its values' origins, which stay in
    # the class file).
    assert parse_object(a.metadata()["instance"], "<meta>") == a.object_class.__class__(
        **{**a.object_class.__dict__, "source_file": "<meta>", "origins": {}})


def test_every_builtin_value_states_its_origin():
    """Issue 28 item 6: which values are literature, which estimates or task design, per value."""
    for obj in builtin_objects().values():
        for layer in obj.layers:
            if layer.hollow:
                assert layer.name not in obj.origins
                continue
            stated = obj.origins.get(layer.name, {})
            assert set(stated) == set(MATERIAL_FIELDS), f"{obj.name}.{layer.name}: {sorted(stated)}"
            assert set(stated.values()) <= set(ORIGINS)
            if "measured" in stated.values() or "analogue" in stated.values():
                assert "[" in layer.source, f"{obj.name}.{layer.name}: a cited value without a citation"


def test_a_calibrated_value_says_so_and_keeps_its_priors_origin():
    objs = builtin_objects()
    carrot, cake = objs["carrot"], objs["cake"]
    assert carrot.calibration is not None and "toughness.core" in carrot.calibration.parameters
    # The core's toughness was a task-design choice before the fit moved it.
    assert carrot.origin_of("core", "toughness") == "calibrated (prior: task-design)"
    assert carrot.origin_of("flesh", "face_pressure").startswith("calibrated (prior: ")
    # The fit never touched the edge stiffness or the dwell: their origins are the file's own.
    stiffness = carrot.origins["flesh"]["indentation_stiffness"]
    assert carrot.origin_of("flesh", "indentation_stiffness") == stiffness
    assert not carrot.origin_of("core", "dwell_time").startswith("calibrated")
    assert cake.calibration is None
    assert cake.origin_of("crumb", "toughness") == cake.origins["crumb"]["toughness"]


def test_a_hollow_layer_with_origins_is_refused(tmp_path):
    f = tmp_path / "hollow.toml"
    cavity = ('name = "cavity"\nrho_inner = 0.5\nhollow = true\norigin = { toughness = "estimate" }\n'
              '[[layers]]\nname = "flesh"\nrho_inner = 0.0')
    f.write_text(GOOD.replace('name = "flesh"\nrho_inner = 0.0', cavity))
    with pytest.raises(InputError, match=r"'layers\[1\]\.origin'.*hollow"):
        load_objects_file(f)


def test_a_file_without_origins_reads_as_unstated(tmp_path):
    f = tmp_path / "apple.toml"
    f.write_text(GOOD)
    (obj,) = load_objects_file(f)
    assert obj.origins == {} and obj.origin_of("skin", "toughness") == "unstated"


def test_origins_round_trip_through_the_writer_and_stay_out_of_trial_logs(tmp_path):
    from cutlab.calibrate.toml import object_text

    for obj in builtin_objects().values():
        f = tmp_path / f"{obj.name}.toml"
        f.write_text(object_text(obj, ["round trip"]))
        (back,) = load_objects_file(f)
        assert back.origins == obj.origins and back.layers == obj.layers
    inst = sample_instance(builtin_objects()["potato"], np.random.default_rng(0), 0)
    assert all("origin" not in layer for layer in inst.metadata()["instance"]["layers"])


def test_the_materials_doc_states_the_files_origins():
    import re
    from collections import Counter
    from pathlib import Path

    doc = (Path(__file__).resolve().parents[2] / "docs" / "materials.md").read_text(encoding="utf-8")
    section = doc.split("## Where each value comes from", 1)[1].split("### ", 1)[0]
    objs = builtin_objects()
    rows = {}
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 2 + len(MATERIAL_FIELDS) and cells[0] in objs:
            rows[cells[0], cells[1]] = cells[2:]
    def shown(o, layer, key):  # the table writes "calibrated (prior: TAG)" as "calibrated / TAG"
        return o.origin_of(layer, key).replace("calibrated (prior: ", "calibrated / ").rstrip(")")

    expected = {(o.name, layer.name): [shown(o, layer.name, k) for k in MATERIAL_FIELDS]
                for o in objs.values() for layer in o.layers if not layer.hollow}
    assert rows == expected
    counts = Counter(t for o in objs.values() for tags in o.origins.values() for t in tags.values())
    said = re.search(r"\*\*(\d+) are measured, (\d+)\s+analogue, (\d+) derived, (\d+) estimates "
                     r"and (\d+) task design\*\*", section)
    assert said is not None
    tags = ("measured", "analogue", "derived", "estimate", "task-design")
    assert [int(x) for x in said.groups()] == [counts[t] for t in tags]
