"""How ``--help`` shows an option's value: typer 0.29 writes ``<bool>`` for a flag, which takes no
value, and ``<list[str]>`` for a repeatable option, which takes one value each time it is given.
Here a flag shows nothing, a repeatable option its element and that it repeats (``<str>
(repeatable)``: ``<str>...`` read as several values to one flag), and an option with a ``metavar``
that metavar (``KEY=VALUE``)."""

from __future__ import annotations

from typing import Any

from typer.core import TyperOption

_typer_display_type = TyperOption.display_type


def _display_type(self: TyperOption, ctx: Any) -> str:
    if getattr(self, "is_flag", False):
        return ""
    if self.metavar:
        return self.metavar
    label = _typer_display_type(self, ctx)
    if label.startswith("<list[") and label.endswith("]>"):
        return f"<{label[6:-2]}> (repeatable)"
    return label


def install() -> None:
    """Use :func:`_display_type` for every option of the cutlab CLI (idempotent)."""
    if TyperOption.display_type is not _display_type:
        TyperOption.display_type = _display_type
