"""The TOML files a calibration writes: fitted object classes and the rig-wide factors."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from cutlab import __version__
from cutlab.atomic import write_text_atomic
from cutlab.calibrate.document import CalibrationDoc
from cutlab.rig.config import RigConfig
from cutlab.rig.objects import ObjectClass


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        if isinstance(v, float) and not math.isfinite(v):
            raise ValueError(f"not a finite number: {v}")
        return repr(float(v)) if isinstance(v, float) else str(v)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):  # an inline table of bare keys (a layer's origins)
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    return json.dumps(str(v))


def object_text(cls: ObjectClass, header: list[str]) -> str:
    """An objects file for ``cls`` (readable by ``load_objects_file``), with comment lines."""
    d = cls.to_dict()
    lines = [f"# {h}" if h else "#" for h in header]
    lines += [f"name = {_toml_value(d['name'])}", f"description = {_toml_value(d['description'])}",
              "", "[shape]"]
    lines += [f"{k} = {_toml_value(v)}" for k, v in d["shape"].items()]
    lines += ["", "[variation]"] + [f"{k} = {_toml_value(v)}" for k, v in d["variation"].items()]
    for layer in d["layers"]:
        lines += ["", "[[layers]]"]
        keys = ["name", "rho_inner", "hollow"] if layer["hollow"] else list(layer)
        if layer["hollow"]:
            keys.append("source")
        lines += [f"{k} = {_toml_value(layer[k])}" for k in keys]
    if "calibration" in d:
        cal = d["calibration"]
        lines += ["", "[calibration]", f"source = {_toml_value(cal['source'])}",
                  f"parameters = {_toml_value(cal['parameters'])}", "samples = ["]
        lines += [f"  {_toml_value(row)}," for row in cal["samples"]]
        lines.append("]")
    return "\n".join(lines) + "\n"


def _header(doc: CalibrationDoc, name: str) -> list[str]:
    res = doc.classes[name]
    lines = [
        f"{name}: calibrated by `cutlab calibrate` (cutlab {__version__})",
        f"dataset: {doc.dataset}, seed {doc.seed}, {doc.evaluations or 0} rig evaluations, "
        f"gains {doc.gain}" + (", joint fit with rig-wide factors" if doc.fit_rig else ""),
        f"fit runs: {', '.join(res.fit_runs)}",
        f"check runs: {', '.join(res.check_runs)}",
        f"loss: {doc.loss or float('nan'):.4f} (prior {doc.prior_loss or float('nan'):.4f})",
        "multipliers of the literature values: "
        + ", ".join(f"{k} x{v:.3f}" for k, v in (res.multipliers or {}).items()),
    ]
    if doc.rig_values:
        lines.append("with the rig-wide factors: "
                     + ", ".join(f"{k} = {v:.4g}" for k, v in doc.rig_values.items()))
    lines += ["held-out median ratios (sim/real): "
              + ", ".join(f"{k} {v:.2f}" for k, v in res.median_ratio.items()), ""]
    return lines


def object_toml(path: Path, cls: ObjectClass, doc: CalibrationDoc) -> None:
    """The fitted class as TOML, its provenance in the header and each layer's source; atomic."""
    note = f"calibrated ({doc.dataset}, seed {doc.seed})"
    layers = tuple(
        layer if layer.hollow else type(layer)(**{**layer.__dict__, "source": f"{layer.source} | {note}"})
        for layer in cls.layers)
    write_text_atomic(path, object_text(type(cls)(**{**cls.__dict__, "layers": layers}),
                                        _header(doc, cls.name)))


def rig_toml(path: Path, config: RigConfig, doc: CalibrationDoc) -> Path:
    """The rig-wide factors as ``--param`` lines and a TOML table of RigConfig fields; atomic."""
    values = doc.rig_values or {}
    lines = [f"# Rig-wide factors fitted by `cutlab calibrate` on {doc.dataset}, seed {doc.seed}",
             f"# over {', '.join(doc.classes)}; adopt them as RigConfig defaults or pass",
             "# " + " ".join(f"--param {k}={v:.6g}" for k, v in values.items()), ""]
    lines += [f"{k} = {_toml_value(float(getattr(config, k)))}" for k in values]
    write_text_atomic(path, "\n".join(lines) + "\n")
    return path
