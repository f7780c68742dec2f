"""Controller specs of an evaluation: what a worker process needs to build a controller.

A spec is typed data (picklable): the baseline and the bounded baseline are fixed-trajectory
controllers with their :class:`~cutlab.rig.controllers.FixedTrajectoryConfig`; the push its
:class:`~cutlab.rig.push.PushConfig`; an MPC variant a model folder and its
:class:`~cutlab.mpc.controller.MpcConfig`, whose optimizer and predictor the variant's name fixes.
Workers load a model once per process and keep it; workers on other machines get the package as
bytes (:func:`ship_models`, :func:`install_models`).

The controllers a campaign knows (docs/evaluation.md, "Controls"):

* ``mpc`` (the paper's shooting) and ``mpc-<optimizer>`` per registered optimizer, with the run's
  learned model;
* ``mpc-cv``, ``mpc-zero`` and ``mpc-arx``: the paper's MPC with a constant-velocity, a zero-motion
  and a linear ARX predictor (:mod:`cutlab.mpc.control_predictors`): what the learned model adds is
  ``mpc`` minus ``mpc-cv``, what its non-linearity adds ``mpc`` minus ``mpc-arx``;
* ``mpc-ensemble``: the paper's MPC planning against every run's model at once (the mean cost over
  the replicas: a plan chosen against their disagreement);
* ``push``: pressing at the MPC's force bound and sawing, no planning (:mod:`cutlab.rig.push`);
* ``baseline``: the tuned fixed-trajectory controller, and ``baseline-bounded``, the same held to the
  MPC's force bound.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cutlab.config import ConfigError, digest, to_table
from cutlab.errors import InputError
from cutlab.model.arx import LinearArx
from cutlab.mpc.controller import MpcConfig
from cutlab.mpc.optimizers import ShootingConfig, controller_name, optimizer_config, optimizer_names
from cutlab.rig.controllers import FixedTrajectoryConfig
from cutlab.rig.push import PushConfig

#: The MPC controllers a campaign knows: name -> (optimizer, predictor). One per registered optimizer
#: (:mod:`cutlab.mpc.optimizers`) with the learned model, and the paper's MPC with each model-free
#: predictor.
MPC_VARIANTS: dict[str, tuple[str, str]] = {
    **{controller_name(name): (name, "model") for name in optimizer_names()},
    "mpc-cv": ("shooting", "constant_velocity"), "mpc-zero": ("shooting", "zero_motion"),
    "mpc-arx": ("shooting", "arx"), "mpc-ensemble": ("shooting", "ensemble")}
#: The MPC variants that plan with a run's learned model (one unit per run in a campaign).
LEARNED = tuple(n for n, (_, predictor) in MPC_VARIANTS.items() if predictor == "model")
BASELINE, BASELINE_BOUNDED, PUSH = "baseline", "baseline-bounded", "push"
#: The fixed-trajectory controllers (tuned per class).
FIXED = (BASELINE, BASELINE_BOUNDED)
KNOWN = (*MPC_VARIANTS, PUSH, *FIXED)
#: A controller's configuration.
ControllerConfig = FixedTrajectoryConfig | PushConfig | MpcConfig

_MODELS: dict[str, Any] = {}  # model folder -> (network, package), loaded once per process
_SHIPPED: dict[str, str] = {}  # model folder -> the sha256 of the bytes it was installed from


@dataclass(frozen=True)
class ControllerSpec:
    """One controller of a campaign.

    Attributes:
        name: one of :data:`KNOWN`.
        config: the fixed-trajectory parameters (baseline, bounded baseline), the push's, or the MPC
            configuration.
        model_dir: the model package folder (MPC variants only).
        arx: the fitted linear ARX the ``mpc-arx`` variant plans with (fitted on the driver from the
            run's training blocks: workers need no blocks).
        ensemble: the other members' model folders of ``mpc-ensemble`` (``model_dir`` is the first).
    """

    name: str
    config: ControllerConfig
    model_dir: str | None = None
    arx: LinearArx | None = None
    ensemble: tuple[str, ...] = ()

    @classmethod
    def baseline(cls, config: FixedTrajectoryConfig | None = None) -> ControllerSpec:
        return cls(BASELINE, config or FixedTrajectoryConfig())

    @classmethod
    def mpc(cls, name: str, config: MpcConfig, model_dir: str) -> ControllerSpec:
        """An MPC variant: its optimizer and predictor are the ones ``name`` stands for, the
        optimizer with ``config``'s settings when ``config`` names that optimizer, else its defaults."""
        if name not in MPC_VARIANTS:
            raise InputError(f"controller {name!r}: not an MPC variant ({', '.join(MPC_VARIANTS)})")
        wanted, predictor = MPC_VARIANTS[name]
        optimizer = config.optimizer if config.optimizer.name == wanted else optimizer_config(wanted)
        return cls(name, dataclasses.replace(config, optimizer=optimizer, predictor=predictor), model_dir)

    @classmethod
    def of(cls, name: str, config: ControllerConfig, model_dir: str | None = None,
           arx: LinearArx | None = None, ensemble: tuple[str, ...] = ()) -> ControllerSpec:
        """The spec of controller ``name`` with ``config`` (an MPC variant: :meth:`mpc`, ``mpc-arx``
        with its ``arx``, ``mpc-ensemble`` with the other members' folders)."""
        if name in MPC_VARIANTS:
            if not isinstance(config, MpcConfig) or model_dir is None:
                raise InputError(f"controller {name!r}: an MPC variant needs an MPC table and a model")
            spec = cls.mpc(name, config, model_dir)
            predictor = spec.config.predictor
            return dataclasses.replace(spec, arx=arx if predictor == "arx" else None,
                                       ensemble=tuple(ensemble) if predictor == "ensemble" else ())
        if name not in KNOWN:
            raise InputError(f"controller {name!r}: not one of {', '.join(KNOWN)}")
        return cls(name, config)

    def params(self) -> dict[str, Any]:
        """The configuration as a table (for documents and reports)."""
        return to_table(self.config)

    def sha(self) -> str:
        """Hash of what the controller is (name and typed configuration; not where its model lies)."""
        return digest([self.name, self.config])[:16]


def check_mpc_base(config: MpcConfig, controllers: tuple[str, ...]) -> MpcConfig:
    """A campaign's MPC table before each variant picks its optimizer and predictor: the controller
    names choose them, so an optimizer the table names (for its settings) must be one of theirs, and
    the predictor is not the table's to choose."""
    if config.predictor != "model":
        raise ConfigError("mpc.predictor", f" = {config.predictor!r}: a campaign's predictors are its "
                          "controllers (mpc-cv: constant_velocity, mpc-zero: zero_motion, mpc-arx: arx)")
    users = [c for c, (optimizer, _) in MPC_VARIANTS.items() if optimizer == config.optimizer.name]
    if config.optimizer != ShootingConfig() and not set(users) & set(controllers):
        raise ConfigError("mpc.optimizer", f" = {config.optimizer.name!r}: its settings are for the "
                          f"{' and '.join(users)} controller, which the campaign does not run (a campaign's "
                          "optimizers are its controllers: "
                          f"{', '.join(f'{c}: {o}' for c, (o, _) in MPC_VARIANTS.items())})")
    return config


def parse_controllers(text: str) -> tuple[str, ...]:
    names = tuple(dict.fromkeys(n.strip() for n in text.split(",") if n.strip()))
    if not names:
        raise ConfigError("campaign.controllers", ": name at least one controller")
    for n in names:
        if n not in KNOWN:
            raise ConfigError("campaign.controllers", f": unknown controller {n!r} "
                              f"(known: {', '.join(KNOWN)})")
    return names


def _model(model_dir: str) -> Any:
    if model_dir not in _MODELS:
        from cutlab.model.package import load_model

        _MODELS[model_dir] = load_model(model_dir)
    return _MODELS[model_dir]


@dataclass(frozen=True)
class ShippedModel:
    """A model package as bytes, for workers that cannot read the driver's folder (a Ray cluster).

    Attributes:
        files: file name -> contents (``model.json``, ``weights.pt``).
        sha256: hash of the files (names and contents), so a worker installs each model once.
    """

    files: dict[str, bytes]
    sha256: str


def ship_models(model_dirs: set[str]) -> dict[str, ShippedModel]:
    """The packages of ``model_dirs`` as bytes, keyed by folder (the key the specs name)."""
    import hashlib

    from cutlab.model.package import WEIGHTS, ModelPackage

    out = {}
    for d in sorted(model_dirs):
        files = {}
        for name in (ModelPackage.FILE, WEIGHTS):
            path = Path(d) / name
            try:
                files[name] = path.read_bytes()
            except OSError as exc:
                raise InputError(f"{path}: cannot read the model package ({exc.strerror})") from None
        h = hashlib.sha256()
        for name, data in files.items():
            h.update(name.encode() + b"\0" + hashlib.sha256(data).digest())
        out[d] = ShippedModel(files, h.hexdigest())
    return out


def install_models(models: dict[str, ShippedModel]) -> None:
    """Load shipped packages (unless this process holds the same bytes already) under the folder
    names the specs use; each is written to a private temporary folder, read, then removed."""
    import tempfile

    from cutlab.model.package import WEIGHTS, ModelPackage, load_model

    for d, shipped in models.items():
        if _SHIPPED.get(d) == shipped.sha256:
            continue
        with tempfile.TemporaryDirectory(prefix="cutlab-model-") as tmp:
            for name in (ModelPackage.FILE, WEIGHTS):  # our names, never the message's
                (Path(tmp) / name).write_bytes(shipped.files[name])
            _MODELS[d] = load_model(tmp)
        _SHIPPED[d] = shipped.sha256


def build(spec: ControllerSpec) -> Any:
    """The controller of a spec (a fresh instance: controllers keep per-trial state)."""
    from cutlab.rig.controllers import FixedTrajectoryController
    from cutlab.rig.push import PushController

    if spec.name in FIXED and isinstance(spec.config, FixedTrajectoryConfig):
        return FixedTrajectoryController(spec.config)
    if spec.name == PUSH and isinstance(spec.config, PushConfig):
        return PushController(spec.config)
    from cutlab.mpc.controller import MpcController

    if spec.name not in MPC_VARIANTS or spec.model_dir is None or not isinstance(spec.config, MpcConfig):
        raise InputError(f"controller {spec.name!r}: not a known controller (with its model)")
    net, package = _model(spec.model_dir)
    return MpcController(net, package, spec.config, name=spec.name, arx=spec.arx,
                         ensemble=[_model(d) for d in spec.ensemble])
