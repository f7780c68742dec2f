"""The deployable model package ``runs/<run-id>/model/``: ``weights.pt`` + ``model.json``."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from cutlab.errors import InputError
from cutlab.model.network import DynamicsConfig, DynamicsNet


def load_model(folder: Path | str) -> tuple[DynamicsNet, dict[str, Any]]:
    """(network in eval mode, model.json) from a model folder; bad files are :class:`InputError`."""
    from cutlab.model.train import load_torch

    folder = Path(folder)
    path = folder / "model.json"
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
        cfg = DynamicsConfig.from_dict(meta["architecture"], f"{path}: architecture")
    except FileNotFoundError:
        raise InputError(f"{folder}: no model.json (not a model package)") from None
    except (json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError) as exc:
        raise InputError(f"{path}: corrupt model.json ({exc})") from None
    net = DynamicsNet(cfg)
    state = load_torch(folder / "weights.pt", "model weights")
    try:
        net.load_state_dict(state)
    except (RuntimeError, KeyError, TypeError, AttributeError) as exc:
        raise InputError(f"{folder / 'weights.pt'}: weights do not fit model.json's architecture "
                         f"({str(exc).splitlines()[0]})") from None
    net.eval()
    return net, meta


def normaliser(meta: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """(mean, std) of the 9 channels (6 state, 3 input) in stats.json order."""
    ch = meta["stats"]["channels"]
    order = meta["stats"]["order"]
    return (np.array([ch[c]["mean"] for c in order]), np.array([ch[c]["std"] for c in order]))


def constant_channels(meta: dict[str, Any]) -> np.ndarray:
    """Which of the 9 channels never varied in the data the statistics were fitted on (stats.json
    order): on the rig X is held exactly, so its relative position is 0 in every block. Such a
    channel's std is 1 by convention, so a prediction on it would be read in metres: its true value is
    the constant, and predictions on it are replaced by it."""
    ch = meta["stats"]["channels"]
    return np.array([ch[c].get("min") is not None and ch[c].get("min") == ch[c].get("max")
                     for c in meta["stats"]["order"]])

