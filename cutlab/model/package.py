"""The deployable model package ``runs/<run-id>/model/``: ``weights.pt`` (a state dict) and
``model.json`` (:class:`ModelPackage`: architecture, block size, rate, input kind, horizon, the
normalisation statistics and the data it was trained on).

Deploying a model needs only this folder: :func:`load_model` gives the network in eval mode and its
package; :class:`cutlab.mpc.predictor.BlockPredictor` applies its normalisation.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from cutlab.documents import Document
from cutlab.errors import InputError
from cutlab.model.checkpoints import load_torch, load_weights, save_torch
from cutlab.model.network import DynamicsConfig, DynamicsNet
from cutlab.preprocess.manifest import Stats

FORMAT = 1
WEIGHTS = "weights.pt"


@dataclass(frozen=True)
class TrainedOn:
    """The blocks a model was trained on: dataset version, preprocessing folder, manifest hash."""

    ref: str
    pre: str
    manifest_sha256: str


@dataclass(frozen=True)
class ModelPackage(Document):
    """``model.json``."""

    FILE = "model.json"
    FORMAT = FORMAT

    run_id: str
    stage: str  # the last stage trained (ae | single | full)
    architecture: DynamicsConfig
    block_size: int  # M
    rate_hz: float  # Hz
    input: str  # measured_force | reference_force
    horizon: int  # H_b the network was trained over
    dataset: TrainedOn
    stats: Stats
    code_version: str
    format: int = FORMAT

    def check(self, where: str) -> ModelPackage:
        if self.block_size != self.architecture.block_size:
            raise InputError(f"{where}: block_size {self.block_size} but the architecture's is "
                             f"{self.architecture.block_size}")
        if not (self.rate_hz > 0 and self.horizon >= 1):
            raise InputError(f"{where}: rate_hz must be positive and horizon at least 1")
        self.stats.check(f"{where}: stats")
        return self


def write_model(folder: Path, net: DynamicsNet, package: ModelPackage) -> None:
    """``weights.pt`` then ``model.json`` (a package is complete once its model.json is there)."""
    save_torch(folder / WEIGHTS, {k: v.clone() for k, v in net.state_dict().items()})
    package.save(folder)


def load_model(folder: Path | str) -> tuple[DynamicsNet, ModelPackage]:
    """(network in eval mode, its package) from a model folder; a bad file is an :class:`InputError`."""
    folder = Path(folder)
    if not ModelPackage.exists_in(folder):
        raise InputError(f"{folder}: no model.json (not a model package)")
    package = ModelPackage.load(folder).check(str(ModelPackage.path_in(folder)))
    net = DynamicsNet(package.architecture)
    load_weights(net, load_torch(folder / WEIGHTS, "model weights"), folder / WEIGHTS,
                 "model.json's architecture")
    import torch

    bad = [name for name, t in net.state_dict().items() if not bool(torch.isfinite(t).all())]
    if bad:  # a NaN weight makes every prediction NaN: refuse it here, not as a table of nan
        raise InputError(f"{folder / WEIGHTS}: non-finite weights in {', '.join(bad[:3])}"
                         + (f" and {len(bad) - 3} more" if len(bad) > 3 else ""))
    net.eval()
    return net, package


#: The model package's folder in a run folder (``runs/<run-id>/model``).
PACKAGE_DIR = "model"


def package_path(run_dir: Path) -> Path:
    """Where a run's model package is (or will be written): ``runs/<run-id>/model``."""
    return run_dir / PACKAGE_DIR


def package_folder(run_dir: Path) -> Path:
    """``runs/<run-id>/model``, which must hold a package."""
    folder = package_path(run_dir)
    if not ModelPackage.exists_in(folder):
        raise InputError(f"{run_dir}: no model package (model/model.json); is the run finished?")
    return folder


__all__ = ["PACKAGE_DIR", "ModelPackage", "TrainedOn", "load_model", "package_folder", "package_path",
           "write_model"]
