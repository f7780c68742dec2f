"""Controller specs of an evaluation: what a worker process needs to build a controller.

A spec is plain data (picklable, JSON-able): the tuned baseline is a fixed-trajectory controller
with its tuned parameters; an MPC variant is a model folder plus its configuration. Workers load a
model once per process and keep it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cutlab.errors import InputError

#: Controller names a campaign knows and the MPC optimizer each stands for.
MPC_VARIANTS = {"mpc": "shooting", "mpc-cem": "cem", "mpc-mppi": "mppi"}
BASELINE = "baseline"
KNOWN = (*MPC_VARIANTS, BASELINE)

_MODELS: dict[str, tuple[Any, dict[str, Any]]] = {}


@dataclass(frozen=True)
class ControllerSpec:
    """One controller of a campaign.

    Attributes:
        name: "baseline" or an MPC variant ("mpc", "mpc-cem", "mpc-mppi").
        params: the fixed-trajectory parameters (baseline) or the MPC configuration table.
        model_dir: the model package folder (MPC only).
    """

    name: str
    params: dict[str, Any] = field(default_factory=dict)
    model_dir: str | None = None


def parse_controllers(text: str) -> tuple[str, ...]:
    names = tuple(dict.fromkeys(n.strip() for n in text.split(",") if n.strip()))
    if not names:
        raise InputError("--controllers: name at least one controller")
    for n in names:
        if n not in KNOWN:
            raise InputError(f"--controllers: unknown controller {n!r} (known: {', '.join(KNOWN)})")
    return names


def _model(model_dir: str) -> tuple[Any, dict[str, Any]]:
    if model_dir not in _MODELS:
        from cutlab.model.package import load_model

        _MODELS[model_dir] = load_model(model_dir)
    return _MODELS[model_dir]


def build(spec: ControllerSpec) -> Any:
    """The controller of a spec (a fresh instance: controllers keep per-trial state)."""
    from cutlab.rig.controllers import FixedTrajectoryConfig, FixedTrajectoryController

    if spec.name == BASELINE:
        return FixedTrajectoryController(FixedTrajectoryConfig(**spec.params))
    from cutlab.mpc.controller import MpcConfig, MpcController

    if spec.name not in MPC_VARIANTS or spec.model_dir is None:
        raise InputError(f"controller {spec.name!r}: not a known controller with a model")
    net, meta = _model(spec.model_dir)
    cfg = MpcConfig.from_dict({**spec.params, "optimizer": MPC_VARIANTS[spec.name]})
    return MpcController(net, meta, cfg, name=spec.name)


def model_folder(run_dir: Path) -> Path:
    folder = run_dir / "model"
    if not (folder / "model.json").exists():
        raise InputError(f"{run_dir}: no model package (model/model.json); is the run finished?")
    return folder
