"""Writing results so that nothing a reader, or a job resumed after a crash, sees is half a file, and the one
convention of sets built in pieces (target sets, gripper sets, grammar datasets)."""

from __future__ import annotations

import json
import os
import secrets
from collections.abc import Callable
from pathlib import Path

MANIFEST = "manifest.json"
"""Written last into a set's folder: its presence marks the set complete."""
HEADER = "header.json"
"""Written first into a set's folder: which set the pieces there belong to."""


def write_atomic(path, content: str | bytes | Callable, mode: str = "w") -> None:
    """Write `content` (text, bytes, or a function of the open file) to a temporary file beside `path`, then rename
    it over `path`: readers see the old file or the new one, never part of one."""
    path = Path(path)
    # Not tempfile.mkstemp: its files are private (0600); open() honours the umask like any file.
    temp = path.with_name(f".{path.name}.{secrets.token_hex(6)}.tmp")
    binary = isinstance(content, bytes) or "b" in mode
    try:
        with open(temp, "xb" if binary else "x") as file:
            content(file) if callable(content) else file.write(content)
        os.replace(temp, path)
    except BaseException:
        temp.unlink(missing_ok=True)
        raise


def write_json(path, payload, indent: int | None = 1) -> None:
    write_atomic(path, json.dumps(payload, indent=indent))


def is_temporary(name: str) -> bool:
    """A file name write_atomic uses while writing."""
    return name.startswith(".") and name.endswith(".tmp")


def open_set(folder, header: dict, what: str) -> dict | None:
    """Before building a set (`what`: 'target set', 'dataset', ...) into `folder`: its manifest when the folder holds
    this set complete (a rerun is a no-op), else None once header.json records the set being built, so the pieces
    an interrupted build left are reused. A folder holding another set, or files of no set, is refused."""
    folder = Path(folder)
    manifest_path, header_path = folder / MANIFEST, folder / HEADER
    if manifest_path.exists():
        try:
            manifest = json.loads(manifest_path.read_text())
        except (OSError, json.JSONDecodeError) as error:
            raise ValueError(f"cannot read {manifest_path}: {error}") from None
        if {k: manifest.get(k) for k in header} == header:
            return manifest
        raise ValueError(f"{folder} already holds a different {what}; choose another folder or delete it")
    if folder.exists() and not folder.is_dir():
        raise ValueError(f"{folder} exists and is not a folder")
    if header_path.exists():
        if json.loads(header_path.read_text()) != header:
            raise ValueError(f"{folder} holds part of a different {what}; choose another folder or delete it")
    elif folder.is_dir():
        foreign = sorted(p.name for p in folder.iterdir() if not is_temporary(p.name))
        if foreign:
            raise ValueError(f"{folder} is not empty and holds no {what} ({', '.join(foreign[:5])}); refusing to "
                             "write into it")
    folder.mkdir(parents=True, exist_ok=True)
    write_json(header_path, header)
    return None


def close_set(folder, manifest: dict) -> dict:
    """Mark a set complete: its manifest, written last (header.json stays, so a set whose manifest is lost is
    rebuilt from its pieces)."""
    write_json(Path(folder) / MANIFEST, manifest)
    return manifest
