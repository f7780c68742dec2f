"""Torch files of runs and model packages: written atomically, read with ``weights_only=True``
(never unpickling arbitrary objects), bad bytes answered with an :class:`InputError` naming the file."""

from __future__ import annotations

import io
import pickle
import re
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
    except pickle.UnpicklingError as exc:
        # torch's text explains how to load the file unsafely (weights_only=False): never passed on
        found = re.search(r"Unsupported global: GLOBAL (\S+)", str(exc))
        if found:
            raise InputError(f"{path}: the {what} holds a Python object ({found.group(1)}), not only "
                             "tensors and plain values; cutlab never unpickles objects (the file was not "
                             "written by cutlab)") from None
        raise InputError(f"{path}: corrupt or unreadable {what} (not a torch file of tensors and plain "
                         "values)") from None
    except Exception as exc:  # torch raises RuntimeError, EOFError, ... on bad bytes
        raise InputError(f"{path}: corrupt or unreadable {what} ({type(exc).__name__}: "
                         f"{_first_line(exc)})") from None


def _first_line(exc: BaseException) -> str:
    """An error's first line without terminal colour codes."""
    return re.sub(r"\x1b\[[0-9;]*m", "", str(exc)).splitlines()[0] if str(exc) else ""


def load_weights(net: torch.nn.Module, state: Any, path: Path, what: str = "the network") -> None:
    """``net.load_state_dict(state)``; weights that do not fit are an InputError naming ``path``."""
    try:
        net.load_state_dict(state)
    except (RuntimeError, KeyError, TypeError, AttributeError) as exc:
        raise InputError(f"{path}: weights do not fit {what} ({str(exc).splitlines()[0]})") from None
