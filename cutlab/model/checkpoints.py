"""Torch files of runs and model packages: written atomically, read with ``weights_only=True``
(never unpickling arbitrary objects), bad bytes answered with an :class:`InputError` naming the file."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import torch

from cutlab.atomic import write_bytes_atomic
from cutlab.errors import InputError

CHECKPOINT = "checkpoint.pt"


def save_torch(path: Path, obj: Any) -> None:
    buf = io.BytesIO()
    torch.save(obj, buf)
    write_bytes_atomic(path, buf.getvalue())


def load_torch(path: Path, what: str) -> Any:
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise InputError(f"{path}: no such {what}") from None
    except Exception as exc:  # torch raises RuntimeError, UnpicklingError, EOFError, ... on bad bytes
        raise InputError(f"{path}: corrupt or unreadable {what} ({type(exc).__name__}: "
                         f"{str(exc).splitlines()[0] if str(exc) else ''})") from None


def load_weights(net: torch.nn.Module, state: Any, path: Path, what: str = "the network") -> None:
    """``net.load_state_dict(state)``; weights that do not fit are an InputError naming ``path``."""
    try:
        net.load_state_dict(state)
    except (RuntimeError, KeyError, TypeError, AttributeError) as exc:
        raise InputError(f"{path}: weights do not fit {what} ({str(exc).splitlines()[0]})") from None
