"""``cutlab objects``: list the object classes and show one's layers and parameters."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from cutlab.cli._state import emit, fail
from cutlab.errors import CutlabError

if TYPE_CHECKING:  # the classes (and numpy) load only when a command runs: the CLI starts at once
    from cutlab.rig.objects import ObjectClass

app = typer.Typer(no_args_is_help=True)

ObjectsFile = Annotated[list[Path] | None, typer.Option(
    "--objects-file", help="Extra object classes from a TOML file (repeatable).")]


@app.command("list")
def list_objects(ctx: typer.Context, objects_file: ObjectsFile = None) -> None:
    """List the object classes: built-in ones and those of --objects-file."""
    from cutlab.rig.objects import object_registry

    try:
        reg = object_registry(objects_file or [])
    except CutlabError as exc:
        fail(ctx, exc)
    rows = [{"name": o.name, "shape": o.shape.kind, "width_m": o.shape.width,
             "height_m": o.shape.height, "layers": [layer.name for layer in o.layers],
             "source_file": o.source_file, "description": o.description} for o in reg.values()]
    lines = [f"{'name':<14}{'shape':<9}{'width mm':>9}{'height mm':>10}  layers"]
    for r in rows:
        lines.append(f"{r['name']:<14}{r['shape']:<9}{1e3 * r['width_m']:>9.1f}"
                     f"{1e3 * r['height_m']:>10.1f}  {', '.join(r['layers'])}")
    emit(ctx, {"objects": rows}, "\n".join(lines))


#: The RigConfig factor that multiplies each material field on the rig (docs/calibration.md).
RIG_FACTOR_OF = {"toughness": "toughness_scale", "face_pressure": "face_pressure_scale",
                 "static_friction": "friction_scale", "kinetic_friction": "friction_scale",
                 "dwell_stiction": "friction_scale"}


def _ensemble_range(obj: ObjectClass, layer: str, key: str) -> tuple[float, float] | None:
    """5th-95th percentile multiplier of a field over the class's calibration ensemble."""
    import numpy as np

    cal = obj.calibration
    # The dwell stiction is a fraction of the static coefficient and is scaled with it.
    name = f"toughness.{layer}" if key == "toughness" else {"dwell_stiction": "static_friction"}.get(key, key)
    if cal is None or name not in cal.parameters:
        return None
    col = np.exp(np.array(cal.samples)[:, cal.parameters.index(name)])
    lo, hi = np.percentile(col, [5, 95])
    return float(lo), float(hi)


@app.command("show")
def show_object(ctx: typer.Context, name: Annotated[str, typer.Argument(help="Object class.")],
                objects_file: ObjectsFile = None) -> None:
    """Show one class: shape, variation, every layer's parameters with units, where each value
    came from, what the rig-wide factors make of it and the calibration's spread."""
    from cutlab.rig.config import RigConfig
    from cutlab.rig.objects import MATERIAL_FIELDS, ORIGINS, get_object

    try:
        obj = get_object(name, objects_file or [])
    except CutlabError as exc:
        fail(ctx, exc)
    rig = RigConfig()
    data = obj.to_dict()
    data["source_file"] = obj.source_file
    data["rig_factors"] = {f: getattr(rig, f) for f in sorted(set(RIG_FACTOR_OF.values()))}
    lines = [f"{obj.name}: {obj.description}",
             f"file: {obj.source_file}",
             f"shape: {obj.shape.kind}, {1e3 * obj.shape.width:.1f} mm wide (Y) x "
             f"{1e3 * obj.shape.height:.1f} mm high (Z)",
             f"variation: size {obj.variation.size_rel_std:.0%}, position "
             f"{1e3 * obj.variation.position_std:.1f} mm, material {obj.variation.material_rel_std:.0%}",
             "rig-wide factors (RigConfig): "
             + ", ".join(f"{k} = {v:.4g}" for k, v in data["rig_factors"].items()),
             "columns: value in the file, on the rig (x rig-wide factor), origin, calibration 5-95 % range",
             "origins: " + "; ".join(f"{k} = {v}" for k, v in ORIGINS.items())]
    if obj.calibration is not None:
        lines.append(f"calibration: {len(obj.calibration.samples)} ensemble members "
                     f"({obj.calibration.source}); trials draw instances from them with "
                     "`--param instance_draw=calibrated`")
    upper = 1.0
    for i, layer in enumerate(obj.layers):
        lines.append(f"layer {layer.name} (rho {layer.rho_inner:.2f}-{upper:.2f})"
                     + (": hollow" if layer.hollow else ""))
        effective = {}
        if not layer.hollow:
            for key, (unit, _lo, _hi) in MATERIAL_FIELDS.items():
                value = getattr(layer, key)
                factor = getattr(rig, RIG_FACTOR_OF[key]) if key in RIG_FACTOR_OF else 1.0
                effective[key] = value * factor
                origin = obj.origin_of(layer.name, key)
                span = _ensemble_range(obj, layer.name, key)
                spread = f"  [{value * factor * span[0]:.4g}-{value * factor * span[1]:.4g}]" if span else ""
                lines.append(f"  {key:<22}{value:>12.6g} {unit:<7}{value * factor:>12.6g}  "
                             f"{origin:<11}{spread}")
        data["layers"][i]["on_rig"] = effective
        if not layer.hollow:
            # "origin" is what the file states; "provenance" adds what a calibration fitted
            data["layers"][i]["provenance"] = {key: obj.origin_of(layer.name, key) for key in MATERIAL_FIELDS}
        if layer.source:
            lines.append(f"  source: {layer.source}")
        upper = layer.rho_inner
    emit(ctx, data, "\n".join(lines))
