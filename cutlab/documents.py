"""The JSON documents the stages hand each other (manifest.json, run.json, model.json, ...), typed.

Each document is a frozen dataclass next to the module that owns it, deriving from
:class:`Document`: its file name (``FILE``) and format version (``FORMAT``) live on the class, and
``load`` / ``save`` are the only places that read or write it. A document missing optional fields
(written by an older cutlab) reads with their defaults; one of an unknown format, or with a field of
the wrong kind, is an :class:`~cutlab.errors.InputError` naming the file and the field.

Optional fields that are ``None`` are left out of the file, so a document reads and writes back to
the same bytes.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import re
from pathlib import Path
from typing import Any, ClassVar, Self

from cutlab.atomic import json_bytes, write_bytes_atomic
from cutlab.config import from_table, to_table
from cutlab.errors import InputError


def _drop_none(doc: Any) -> Any:
    if isinstance(doc, dict):
        return {k: _drop_none(v) for k, v in doc.items() if v is not None}
    if isinstance(doc, list):
        return [_drop_none(v) for v in doc]
    return doc


def read_json(path: Path, what: str) -> Any:
    """A JSON file's content; a missing, unreadable or malformed file is an InputError saying ``what``."""
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"{path}: no such file (no {what} here)") from None
    except (OSError, UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise InputError(f"{path}: corrupt {what} ({type(exc).__name__}: {exc})") from None


def plain(obj: Any) -> Any:
    """A dataclass as JSON data, optional fields that are None left out."""
    return _drop_none(to_table(obj))


def _in_words(exc: Exception) -> str:
    """A construction error without Python's words: ``ModelPackage.__init__() missing 1 required
    positional argument: 'stats'`` becomes ``no 'stats'``."""
    text = str(exc)
    missing = re.search(r"missing \d+ required (?:positional |keyword-only )?arguments?: (.+)$", text)
    if missing:
        return f"no {missing.group(1).replace(', and ', ', ').replace(' and ', ', ')}"
    return re.sub(r"^\w+\.__init__\(\) ", "", text)


class Document:
    """Mixin of a frozen dataclass stored as one JSON file in a folder."""

    FILE: ClassVar[str]
    FORMAT: ClassVar[int | None] = None  # the ``format`` field a file must carry (None: no field)

    def to_dict(self) -> dict[str, Any]:
        return plain(self)

    @classmethod
    def from_dict(cls, doc: Any, where: str) -> Self:
        if not isinstance(doc, dict):
            raise InputError(f"{where}: expected a JSON object")
        if cls.FORMAT is not None and doc.get("format") != cls.FORMAT:
            raise InputError(f"{where}: format {doc.get('format')!r}, this cutlab reads {cls.FILE} "
                             f"of format {cls.FORMAT}")
        try:
            return from_table(cls, doc, where)
        except (TypeError, ValueError) as exc:  # a dataclass's own checks on a value of the right kind
            raise InputError(f"{where}: malformed ({_in_words(exc)})") from None

    @classmethod
    def path_in(cls, folder: Path) -> Path:
        return Path(folder) / cls.FILE

    @classmethod
    def exists_in(cls, folder: Path) -> bool:
        return cls.path_in(folder).is_file()

    @classmethod
    def load(cls, folder: Path, file: str | None = None) -> Self:
        path = Path(folder) / (file or cls.FILE)
        return cls.from_dict(read_json(path, cls.FILE), str(path))

    def to_bytes(self) -> bytes:
        return json_bytes(self.to_dict())

    def save(self, folder: Path, file: str | None = None) -> str:
        """Write the document into ``folder`` (as ``FILE``, or ``file``) atomically; returns its sha256."""
        return write_bytes_atomic(Path(folder) / (file or self.FILE), self.to_bytes())

    def replace(self, **changes: Any) -> Self:
        return dataclasses.replace(self, **changes)  # type: ignore[type-var]

    @classmethod
    def file_sha256(cls, folder: Path) -> str:
        """sha256 of the stored file (what other documents cite it by)."""
        path = cls.path_in(folder)
        try:
            return hashlib.sha256(path.read_bytes()).hexdigest()
        except FileNotFoundError:
            raise InputError(f"{path}: no such file (no {cls.FILE} here)") from None
