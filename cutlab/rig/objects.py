"""Object classes as data: the TOML schema, its validation, the built-in registry, instances.

An object is an extruded cross-section in the world Y-Z plane (the knife's plane), clamped to the
table, made of nested layers. A layer occupies a band of the normalised radial coordinate ``rho``
of the shape (0 at the centre, 1 on the surface): for an ellipse of half-axes ``a`` (Y) and ``b``
(Z) around its centre, ``rho = sqrt((y/a)^2 + (z/b)^2)``; for a box, ``rho = max(|y|/a, |z|/b)``.
Layers are listed from the outside in; each starts at its ``rho_inner`` and reaches up to the
``rho_inner`` of the layer before it (the first reaches 1). The last layer must start at 0.

Schema of an objects file (one object per file, or several under ``[[object]]`` tables)::

    name = "carrot"                  # identifier: lowercase letters, digits, '_'
    description = "..."
    [shape]
    kind = "circle"                  # circle | ellipse | box
    width = 0.030                    # m, extent along Y (sawing axis)
    height = 0.030                   # m, extent along Z (cutting axis); circle needs width == height
    [variation]                      # per-seed instance jitter (all optional, defaults below)
    size_rel_std = 0.05              # relative std of width and height (1)
    position_std = 0.002             # m, std of the object's Y offset on the table
    material_rel_std = 0.08          # relative std (log-normal) of every layer's material values
    [[layers]]
    name = "skin"
    rho_inner = 0.92
    hollow = false                   # a cavity: no material at all (the other fields are ignored)
    toughness = 900.0                # J/m^2, energy per unit cut area for a kitchen knife
    indentation_stiffness = 4.0e5    # N/m^2, edge spring per unit edge length
    face_pressure = 2000.0           # Pa, normal pressure of the cut faces on the blade
    static_friction = 0.6            # 1, blade-material static coefficient
    kinetic_friction = 0.4           # 1, kinetic coefficient (<= static)
    viscosity = 20.0                 # Pa s/m, viscous shear of the faces per unit sliding speed
    dwell_stiction = 0.0             # 1, extra static coefficient gained when the blade dwells
    dwell_time = 1.0                 # s, time constant of that gain
    source = "..."                   # where the values come from
    origin = { toughness = "analogue", face_pressure = "derived", ... }   # optional: per value,
                                     # one of ORIGINS (what kind of source the value has)
    [calibration]                    # optional: what a fit to real runs left uncertain
    source = "..."                   # the fit (dataset, seed, method)
    parameters = ["toughness.skin", "face_pressure", ...]   # names of material_parameters()
    samples = [[0.1, -0.2, ...], ...]  # ensemble members: log-multipliers of the values above

``origin`` says, per material value, what kind of source ``source`` gives it (:data:`ORIGINS`);
every built-in class states all of them, and ``cutlab objects show`` prints them (a value a
calibration fitted is shown as calibrated, with its prior's origin).

An instance draws its material either by jittering every value log-normally by
``material_rel_std`` (``draw="jitter"``, the default) or, for a calibrated class, by taking one
member of the calibration ensemble (``draw="calibrated"``: domain randomisation from the data).
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Iterable
from dataclasses import dataclass, field, fields, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from cutlab.errors import InputError

SHAPE_KINDS = ("circle", "ellipse", "box")
_NAME_RE = re.compile(r"^[a-z][a-z0-9_]*$")

# Material fields with their units and admissible ranges (inclusive); validation uses these.
MATERIAL_FIELDS: dict[str, tuple[str, float, float]] = {
    "toughness": ("J/m^2", 0.0, 1.0e6),
    "indentation_stiffness": ("N/m^2", 1.0e3, 1.0e9),
    "face_pressure": ("Pa", 0.0, 1.0e6),
    "static_friction": ("1", 0.0, 3.0),
    "kinetic_friction": ("1", 0.0, 3.0),
    "viscosity": ("Pa s/m", 0.0, 1.0e6),
    "dwell_stiction": ("1", 0.0, 3.0),
    "dwell_time": ("s", 1.0e-3, 1.0e3),
}


#: What kind of source a material value has, strongest first (``origin`` in a layer table).
ORIGINS: dict[str, str] = {
    "measured": "measured on this food in a cited reference",
    "analogue": "a cited measurement of another food or tissue, or a range over foods",
    "derived": "computed from other values or the real robot data by a stated formula",
    "estimate": "no source: a judgement",
    "task-design": "chosen to reproduce a behaviour the paper reports",
}


@dataclass(frozen=True)
class Layer:
    """One layer of an object's cross-section (see the module docstring for units)."""

    name: str
    rho_inner: float
    hollow: bool = False
    toughness: float = 0.0
    indentation_stiffness: float = 4.0e5
    face_pressure: float = 0.0
    static_friction: float = 0.0
    kinetic_friction: float = 0.0
    viscosity: float = 0.0
    dwell_stiction: float = 0.0
    dwell_time: float = 1.0
    source: str = ""

    def material(self) -> dict[str, float]:
        """The layer's material values by field name."""
        return {k: float(getattr(self, k)) for k in MATERIAL_FIELDS}


@dataclass(frozen=True)
class Shape:
    """Cross-section outline in the Y-Z plane."""

    kind: str
    width: float  # m, along Y
    height: float  # m, along Z

    def rho(self, y: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Normalised radial coordinate of points ``(y, z)`` relative to the shape's centre.

        Args:
            y, z: arrays of equal shape (m), measured from the cross-section's centre.
        """
        a, b = 0.5 * self.width, 0.5 * self.height
        if self.kind == "box":
            return np.maximum(np.abs(y) / a, np.abs(z) / b)
        return np.sqrt((y / a) ** 2 + (z / b) ** 2)


@dataclass(frozen=True)
class Variation:
    """Per-seed instance jitter of an object class."""

    size_rel_std: float = 0.05
    position_std: float = 0.002
    material_rel_std: float = 0.08


#: How an instance draws its material (see the module docstring).
INSTANCE_DRAWS = ("jitter", "calibrated")
#: Class-wide fitted material quantities (after one toughness per material layer).
SHARED_PARAMETERS = ("face_pressure", "static_friction", "kinetic_friction", "viscosity")
#: Friction coefficients stay within this range when scaled (wet tissue on steel).
FRICTION_RANGE = (0.05, 1.2)


@dataclass(frozen=True)
class Calibration:
    """What a fit to real runs left uncertain: an ensemble of parameter vectors that fit.

    Attributes:
        parameters: names of :meth:`ObjectClass.material_parameters` the members set.
        samples: ensemble members, each the log-multipliers (``len(parameters)``) of the class's
            own values; drawing a member uniformly draws from the fit's spread.
        source: which fit made them.
    """

    parameters: tuple[str, ...]
    samples: tuple[tuple[float, ...], ...]
    source: str = ""


@dataclass(frozen=True)
class ObjectClass:
    """An object class as read from its TOML file."""

    name: str
    shape: Shape
    layers: tuple[Layer, ...]
    variation: Variation = field(default_factory=Variation)
    description: str = ""
    source_file: str = ""
    calibration: Calibration | None = None
    #: Per layer name, per material field: its :data:`ORIGINS` tag, as the file states them.
    origins: dict[str, dict[str, str]] = field(default_factory=dict, hash=False)  # a class stays hashable

    def origin_of(self, layer: str, key: str) -> str:
        """Where ``layer``'s value ``key`` comes from: ``"calibrated"`` when the class's
        calibration fitted it (``"calibrated (prior: TAG)"`` where the file states the prior's
        origin), else the file's :data:`ORIGINS` tag, ``"unstated"`` where it gives none."""
        stated = self.origins.get(layer, {}).get(key)
        params = self.calibration.parameters if self.calibration is not None else ()
        if f"{key}.{layer}" in params or key in params:
            return f"calibrated (prior: {stated})" if stated else "calibrated"
        return stated or "unstated"

    def material_parameters(self) -> tuple[str, ...]:
        """Names of the fitted material quantities: the toughness of each material layer, then
        :data:`SHARED_PARAMETERS` (all layers together)."""
        tough = tuple(f"toughness.{layer.name}" for layer in self.layers if not layer.hollow)
        return tough + SHARED_PARAMETERS

    def layer_at(self, rho: np.ndarray) -> np.ndarray:
        """Index of the layer at each normalised radius ``rho`` (-1 outside, ``rho > 1``)."""
        rho = np.asarray(rho)
        idx = np.full(rho.shape, -1, dtype=np.int64)
        upper = 1.0
        for i, layer in enumerate(self.layers):
            inside = (rho <= upper) & (rho >= layer.rho_inner)
            idx = np.where(inside & (idx < 0), i, idx)
            upper = layer.rho_inner
        return idx

    def to_dict(self, origins: bool = True) -> dict[str, Any]:
        """A TOML/JSON-shaped dict that :func:`parse_object` reads back to an equal object.

        ``origins=False`` leaves the values' origins out: an instance's metadata in a trial log
        describes the material the trial ran with, not the class file's provenance (and the logs
        made before origins existed keep their bytes)."""
        def layer_dict(layer: Layer) -> dict[str, Any]:
            d = {f.name: getattr(layer, f.name) for f in fields(Layer)}
            if origins and self.origins.get(layer.name):
                d["origin"] = dict(self.origins[layer.name])
            return d

        return {
            "name": self.name,
            "description": self.description,
            "shape": {"kind": self.shape.kind, "width": self.shape.width,
                      "height": self.shape.height},
            "variation": {f.name: getattr(self.variation, f.name) for f in fields(Variation)},
            "layers": [layer_dict(layer) for layer in self.layers],
            **({} if self.calibration is None else {"calibration": {
                "source": self.calibration.source, "parameters": list(self.calibration.parameters),
                "samples": [list(m) for m in self.calibration.samples]}}),
        }


def scale_friction(static: float, kinetic: float, m_static: float, m_kinetic: float) -> tuple[float, float]:
    """Scaled coefficients within :data:`FRICTION_RANGE`, static never below kinetic."""
    lo, hi = FRICTION_RANGE
    mu_s = min(max(static * m_static, lo), hi)
    return mu_s, min(max(kinetic * m_kinetic, lo), mu_s)


def scaled_class(cls: ObjectClass, x: Iterable[float], names: Iterable[str] | None = None) -> ObjectClass:
    """The class with its material values multiplied by ``exp(x)``.

    Args:
        x: log-multipliers, one per name.
        names: names of :meth:`ObjectClass.material_parameters` (default: all of them, in order);
            quantities not named keep their values.
    """
    names = tuple(cls.material_parameters() if names is None else names)
    m = dict.fromkeys(cls.material_parameters(), 1.0)
    m.update(zip(names, np.exp(np.asarray(list(x), dtype=float)).tolist(), strict=True))
    layers = []
    for layer in cls.layers:
        if layer.hollow:
            layers.append(layer)
            continue
        mu_s, mu_k = scale_friction(layer.static_friction, layer.kinetic_friction,
                                    m["static_friction"], m["kinetic_friction"])
        layers.append(replace(
            layer,
            toughness=layer.toughness * m[f"toughness.{layer.name}"],
            face_pressure=layer.face_pressure * m["face_pressure"],
            static_friction=mu_s,
            kinetic_friction=mu_k,
            viscosity=layer.viscosity * m["viscosity"],
            # The aging gain is a fraction of the static coefficient (rate-and-state friction):
            # it scales with it, or a lowered mu_s would leave an outsized dwell grip.
            dwell_stiction=layer.dwell_stiction * m["static_friction"],
        ))
    return replace(cls, layers=tuple(layers))


@dataclass(frozen=True)
class ObjectInstance:
    """One concrete object on the rig: a class after the seed's jitter.

    Attributes:
        object_class: the jittered class (its shape and layers are the instance's).
        base_class: the class as loaded, before jitter.
        y_offset: m, offset of the cross-section's centre from the nominal position along Y.
        seed: the seed the jitter was drawn with.
        factors: the drawn multipliers, for the trial's metadata.
    """

    object_class: ObjectClass
    base_class: ObjectClass
    y_offset: float
    seed: int
    factors: dict[str, float]

    def metadata(self) -> dict[str, Any]:
        """Instance parameters for the trial log."""
        return {
            "class": self.base_class.name,
            "seed": self.seed,
            "y_offset_m": self.y_offset,
            "factors": self.factors,
            "instance": self.object_class.to_dict(origins=False),
        }


def sample_instance(cls: ObjectClass, rng: np.random.Generator, seed: int,
                    draw: str = "jitter") -> ObjectInstance:
    """Draw an instance of ``cls``: size, position and material from ``rng``.

    Size factors are normal around 1 (clipped to +-3 std). The material is either jittered
    log-normally, one factor per layer and field (``draw="jitter"``: no two peppers alike while
    the class keeps its character), or, with ``draw="calibrated"``, one member of the class's
    calibration ensemble (a class without one is jittered as before).
    """
    if draw not in INSTANCE_DRAWS:
        raise InputError(f"instance draw {draw!r}: expected one of {', '.join(INSTANCE_DRAWS)}")
    v = cls.variation

    def size_factor() -> float:
        return float(1.0 + v.size_rel_std * np.clip(rng.standard_normal(), -3.0, 3.0))

    fw = size_factor()
    fh = fw if cls.shape.kind == "circle" else size_factor()
    shape = replace(cls.shape, width=cls.shape.width * fw, height=cls.shape.height * fh)
    y_offset = float(v.position_std * np.clip(rng.standard_normal(), -3.0, 3.0))
    factors: dict[str, float] = {"width": fw, "height": fh}
    if draw == "calibrated" and cls.calibration is not None:
        cal = cls.calibration
        k = int(rng.integers(len(cal.samples)))
        factors["calibration_member"] = float(k)
        layers = list(scaled_class(cls, cal.samples[k], cal.parameters).layers)
    else:
        layers = _jittered_layers(cls, v, rng, factors)
    # The instance is one draw: it does not carry the ensemble it came from.
    inst_cls = replace(cls, shape=shape, layers=tuple(layers), calibration=None)
    return ObjectInstance(inst_cls, cls, y_offset, seed, factors)


def _jittered_layers(cls: ObjectClass, v: Variation, rng: np.random.Generator,
                     factors: dict[str, float]) -> list[Layer]:
    layers = []
    for layer in cls.layers:
        if layer.hollow:
            layers.append(layer)
            continue
        changes = {}
        for key in MATERIAL_FIELDS:
            if key == "dwell_time":
                continue
            f = float(np.exp(v.material_rel_std * np.clip(rng.standard_normal(), -3.0, 3.0)))
            factors[f"{layer.name}.{key}"] = f
            changes[key] = getattr(layer, key) * f
        # Jitter keeps static >= kinetic: scale both by the same draw.
        changes["static_friction"] = layer.static_friction * factors[f"{layer.name}.kinetic_friction"]
        factors[f"{layer.name}.static_friction"] = factors[f"{layer.name}.kinetic_friction"]
        layers.append(replace(layer, **changes))
    return layers


# ----------------------------------------------------------------------------------------------
# Parsing and validation


def _fail(origin: str, where: str, problem: str) -> InputError:
    return InputError(f"{origin}: field '{where}': {problem}")


def _number(origin: str, where: str, value: Any, lo: float, hi: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise _fail(origin, where, f"expected a number, got {type(value).__name__}")
    x = float(value)
    if not math.isfinite(x) or x < lo or x > hi:
        raise _fail(origin, where, f"{x!r} is outside [{lo:g}, {hi:g}]")
    return x


def _table(origin: str, where: str, value: Any) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise _fail(origin, where, "expected a table")
    return value


def _check_keys(origin: str, where: str, table: dict[str, Any], allowed: Iterable[str]) -> None:
    allowed = set(allowed)
    for key in table:
        if key not in allowed:
            raise _fail(origin, f"{where}{key}", f"unknown field (allowed: {', '.join(sorted(allowed))})")


def parse_object(data: dict[str, Any], origin: str) -> ObjectClass:
    """Validate one object's TOML table and build the class.

    Raises:
        InputError: naming ``origin`` (the file) and the offending field.
    """
    _check_keys(origin, "", data, ("name", "description", "shape", "variation", "layers", "calibration"))
    name = data.get("name")
    if not isinstance(name, str) or not _NAME_RE.match(name):
        raise _fail(origin, "name", "expected an identifier of lowercase letters, digits and '_'")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise _fail(origin, "description", "expected a string")

    if "shape" not in data:
        raise _fail(origin, "shape", "missing")
    sh = _table(origin, "shape", data["shape"])
    _check_keys(origin, "shape.", sh, ("kind", "width", "height"))
    kind = sh.get("kind")
    if kind not in SHAPE_KINDS:
        raise _fail(origin, "shape.kind", f"expected one of {', '.join(SHAPE_KINDS)}, got {kind!r}")
    for key in ("width", "height"):
        if key not in sh:
            raise _fail(origin, f"shape.{key}", "missing")
    width = _number(origin, "shape.width", sh["width"], 0.005, 0.15)
    height = _number(origin, "shape.height", sh["height"], 0.005, 0.10)
    if kind == "circle" and abs(width - height) > 1e-9:
        raise _fail(origin, "shape.height", "a circle needs height == width (use 'ellipse')")

    var = _table(origin, "variation", data.get("variation", {}))
    _check_keys(origin, "variation.", var, [f.name for f in fields(Variation)])
    variation = Variation(
        size_rel_std=_number(origin, "variation.size_rel_std", var.get("size_rel_std", 0.05), 0, 0.3),
        position_std=_number(origin, "variation.position_std", var.get("position_std", 0.002), 0, 0.02),
        material_rel_std=_number(origin, "variation.material_rel_std",
                                 var.get("material_rel_std", 0.08), 0, 0.5),
    )

    raw_layers = data.get("layers")
    if not isinstance(raw_layers, list) or not raw_layers:
        raise _fail(origin, "layers", "expected a non-empty array of tables ([[layers]])")
    layers: list[Layer] = []
    upper = 1.0
    layer_keys = [f.name for f in fields(Layer)] + ["origin"]
    origins: dict[str, dict[str, str]] = {}
    for i, raw in enumerate(raw_layers):
        where = f"layers[{i}]"
        raw = _table(origin, where, raw)
        _check_keys(origin, f"{where}.", raw, layer_keys)
        lname = raw.get("name")
        if not isinstance(lname, str) or not _NAME_RE.match(lname):
            raise _fail(origin, f"{where}.name", "expected an identifier")
        if "rho_inner" not in raw:
            raise _fail(origin, f"{where}.rho_inner", "missing")
        rho_inner = _number(origin, f"{where}.rho_inner", raw["rho_inner"], 0.0, 1.0)
        if rho_inner >= upper:
            raise _fail(origin, f"{where}.rho_inner",
                        f"{rho_inner:g} must be below the previous layer's ({upper:g}); "
                        "layers go from the outside in")
        hollow = raw.get("hollow", False)
        if not isinstance(hollow, bool):
            raise _fail(origin, f"{where}.hollow", "expected true or false")
        source = raw.get("source", "")
        if not isinstance(source, str):
            raise _fail(origin, f"{where}.source", "expected a string")
        values: dict[str, float] = {}
        if not hollow:
            for key, (_unit, lo, hi) in MATERIAL_FIELDS.items():
                if key in ("dwell_stiction", "dwell_time", "viscosity") and key not in raw:
                    continue
                if key not in raw:
                    raise _fail(origin, f"{where}.{key}", "missing")
                values[key] = _number(origin, f"{where}.{key}", raw[key], lo, hi)
            if values["kinetic_friction"] > values["static_friction"]:
                raise _fail(origin, f"{where}.kinetic_friction",
                            "must not exceed static_friction (static is above kinetic)")
        if "origin" in raw:
            if hollow:
                raise _fail(origin, f"{where}.origin", "a hollow layer has no values to give origins of")
            origins[lname] = _parse_origins(origin, f"{where}.origin", raw["origin"])
        layers.append(Layer(name=lname, rho_inner=rho_inner, hollow=hollow, source=source, **values))
        upper = rho_inner
    if layers[-1].rho_inner != 0.0:
        raise _fail(origin, f"layers[{len(layers) - 1}].rho_inner",
                    "the innermost layer must start at 0")
    if layers[0].hollow:
        raise _fail(origin, "layers[0].hollow", "the outermost layer cannot be hollow")
    cls = ObjectClass(name=name, shape=Shape(kind, width, height), layers=tuple(layers),
                      variation=variation, description=description, source_file=origin, origins=origins)
    if "calibration" in data:
        cls = replace(cls, calibration=_parse_calibration(origin, data["calibration"], cls))
    return cls


def _parse_origins(origin: str, where: str, raw: Any) -> dict[str, str]:
    table = _table(origin, where, raw)
    _check_keys(origin, f"{where}.", table, MATERIAL_FIELDS)
    for key, tag in table.items():
        if not isinstance(tag, str) or tag not in ORIGINS:
            raise _fail(origin, f"{where}.{key}", f"expected one of {', '.join(ORIGINS)}, got {tag!r}")
    return {key: table[key] for key in MATERIAL_FIELDS if key in table}


#: A member's log-multiplier stays within a factor of 20 of the class's value.
_MAX_LOG_MULTIPLIER = math.log(20.0)


def _parse_calibration(origin: str, raw: Any, cls: ObjectClass) -> Calibration:
    table = _table(origin, "calibration", raw)
    _check_keys(origin, "calibration.", table, ("source", "parameters", "samples"))
    source = table.get("source", "")
    if not isinstance(source, str):
        raise _fail(origin, "calibration.source", "expected a string")
    names = table.get("parameters")
    known = cls.material_parameters()
    if (not isinstance(names, list) or not names or len(set(names)) != len(names)
            or not all(isinstance(n, str) and n in known for n in names)):
        raise _fail(origin, "calibration.parameters",
                    f"expected distinct names among {', '.join(known)}")
    samples = table.get("samples")
    if not isinstance(samples, list) or not samples:
        raise _fail(origin, "calibration.samples", "expected a non-empty array of arrays")
    rows = []
    for i, row in enumerate(samples):
        where = f"calibration.samples[{i}]"
        if not isinstance(row, list) or len(row) != len(names):
            raise _fail(origin, where, f"expected {len(names)} numbers (one per parameter)")
        rows.append(tuple(_number(origin, where, v, -_MAX_LOG_MULTIPLIER, _MAX_LOG_MULTIPLIER) for v in row))
    return Calibration(tuple(names), tuple(rows), source)


def load_objects_file(path: str | Path) -> list[ObjectClass]:
    """Read an objects file: one object at the top level, or several as ``[[object]]`` tables."""
    path = Path(path)
    origin = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(f"{origin}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{origin}: cannot read: {exc}") from None
    try:
        data = tomllib.loads(text)
    except (tomllib.TOMLDecodeError, RecursionError) as exc:  # RecursionError: absurdly deep nesting
        raise InputError(f"{origin}: not valid TOML: {exc}") from None
    if "object" in data:
        items = data["object"]
        if not isinstance(items, list) or len(data) != 1:
            raise _fail(origin, "object", "expected only [[object]] tables at the top level")
        return [parse_object(_table(origin, f"object[{i}]", it), origin) for i, it in enumerate(items)]
    return [parse_object(data, origin)]


BUILTIN_NAMES = ("cake", "cucumber", "zucchini", "cheese", "bell_pepper", "red_pepper",
                 "lemon", "banana", "potato", "carrot")


def builtin_objects() -> dict[str, ObjectClass]:
    """The ten built-in object classes, read from the package's TOML files."""
    out: dict[str, ObjectClass] = {}
    root = resources.files("cutlab.rig") / "objects"
    for name in BUILTIN_NAMES:
        res = root / f"{name}.toml"
        data = tomllib.loads(res.read_text(encoding="utf-8"))
        obj = parse_object(data, f"cutlab/rig/objects/{name}.toml")
        out[obj.name] = obj
    return out


def object_registry(objects_files: Iterable[str | Path] = ()) -> dict[str, ObjectClass]:
    """Built-in classes plus those of the user's files (a user file may override a built-in)."""
    reg = builtin_objects()
    for f in objects_files:
        for obj in load_objects_file(f):
            reg[obj.name] = obj
    return reg


def get_object(name: str, objects_files: Iterable[str | Path] = ()) -> ObjectClass:
    """Look an object class up by name; an unknown name is an :class:`InputError`."""
    reg = object_registry(objects_files)
    if name not in reg:
        raise InputError(f"unknown object '{name}' (known: {', '.join(sorted(reg))})")
    return reg[name]
