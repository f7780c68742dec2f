"""Controller specs of an evaluation: what a worker process needs to build a controller.

A spec is typed data (picklable): the baseline is a fixed-trajectory controller with its
:class:`~cutlab.rig.controllers.FixedTrajectoryConfig`; an MPC variant is a model folder and its
:class:`~cutlab.mpc.controller.MpcConfig`, whose optimizer the variant's name fixes. Workers load a
model once per process and keep it; workers on other machines get the package as bytes
(:func:`ship_models`, :func:`install_models`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cutlab.config import ConfigError, digest, to_table
from cutlab.errors import InputError
from cutlab.mpc.controller import MpcConfig
from cutlab.mpc.optimizers import ShootingConfig, controller_name, optimizer_config, optimizer_names
from cutlab.rig.controllers import FixedTrajectoryConfig

#: Controller names a campaign knows and the MPC optimizer each stands for (one per registered
#: optimizer, :mod:`cutlab.mpc.optimizers`).
MPC_VARIANTS = {controller_name(name): name for name in optimizer_names()}
BASELINE = "baseline"
KNOWN = (*MPC_VARIANTS, BASELINE)

_MODELS: dict[str, Any] = {}  # model folder -> (network, package), loaded once per process
_SHIPPED: dict[str, str] = {}  # model folder -> the sha256 of the bytes it was installed from


@dataclass(frozen=True)
class ControllerSpec:
    """One controller of a campaign.

    Attributes:
        name: "baseline" or an MPC variant (:data:`MPC_VARIANTS`).
        config: the fixed-trajectory parameters (baseline) or the MPC configuration.
        model_dir: the model package folder (MPC only).
    """

    name: str
    config: FixedTrajectoryConfig | MpcConfig
    model_dir: str | None = None

    @classmethod
    def baseline(cls, config: FixedTrajectoryConfig | None = None) -> ControllerSpec:
        return cls(BASELINE, config or FixedTrajectoryConfig())

    @classmethod
    def mpc(cls, name: str, config: MpcConfig, model_dir: str) -> ControllerSpec:
        """An MPC variant: its optimizer is the one ``name`` stands for, with ``config``'s settings
        when ``config`` names that optimizer, else that optimizer's defaults."""
        if name not in MPC_VARIANTS:
            raise InputError(f"controller {name!r}: not an MPC variant ({', '.join(MPC_VARIANTS)})")
        wanted = MPC_VARIANTS[name]
        optimizer = config.optimizer if config.optimizer.name == wanted else optimizer_config(wanted)
        return cls(name, dataclasses.replace(config, optimizer=optimizer), model_dir)

    def params(self) -> dict[str, Any]:
        """The configuration as a table (for documents and reports)."""
        return to_table(self.config)

    def sha(self) -> str:
        """Hash of what the controller is (name and typed configuration; not where its model lies)."""
        return digest([self.name, self.config])[:16]


def check_mpc_base(config: MpcConfig, controllers: tuple[str, ...]) -> MpcConfig:
    """A campaign's MPC table before each variant picks its optimizer: the controller names choose
    the optimizers, so an optimizer the table names (for its settings) must be one of theirs."""
    wanted = controller_name(config.optimizer.name)
    if config.optimizer != ShootingConfig() and wanted not in controllers:
        raise ConfigError("mpc.optimizer", f" = {config.optimizer.name!r}: its settings are for the "
                          f"{wanted} controller, which the campaign does not run (a campaign's optimizers "
                          f"are its controllers: {', '.join(f'{c}: {o}' for c, o in MPC_VARIANTS.items())})")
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

    if spec.name == BASELINE and isinstance(spec.config, FixedTrajectoryConfig):
        return FixedTrajectoryController(spec.config)
    from cutlab.mpc.controller import MpcController

    if spec.name not in MPC_VARIANTS or spec.model_dir is None or not isinstance(spec.config, MpcConfig):
        raise InputError(f"controller {spec.name!r}: not a known controller with a model")
    net, package = _model(spec.model_dir)
    return MpcController(net, package, spec.config, name=spec.name)
