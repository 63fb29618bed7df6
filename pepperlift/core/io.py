"""Atomic file output: write to a temporary sibling, then rename, so no half-written file is left.

The one implementation of each output mechanism: single files (:func:`atomic_write_bytes` and the
JSON / PNG / CSV writers on it) and whole folders (:func:`staged_folder`). A leaf module: it imports
nothing of this package.
"""

from __future__ import annotations

import csv
import functools
import io
import json
import math
import os
import shutil
import tempfile
import zipfile
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

import numpy as np
from PIL import Image


@functools.cache
def _umask() -> int:
    """The process umask (read once, on the first write: reading it means setting it and back)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp creates 0600; give the file ordinary permissions
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def _check_finite(value, where: str = "") -> None:
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"non-finite number at {where or 'top level'}: {value}")
    if isinstance(value, dict):
        for key, item in value.items():
            _check_finite(item, f"{where}.{key}" if where else str(key))
    elif isinstance(value, (list, tuple)):
        for index, item in enumerate(value):
            _check_finite(item, f"{where}[{index}]")


def write_json(path: str | Path, data) -> Path:
    """Write JSON atomically; NaN and infinity are refused (metrics must stay parseable)."""
    _check_finite(data)
    return atomic_write_bytes(path, (json.dumps(data, indent=2, sort_keys=True) + "\n").encode())


def png_bytes(image: np.ndarray | Image.Image) -> bytes:
    """Deterministic PNG encoding (no timestamps or metadata)."""
    if isinstance(image, np.ndarray):
        image = Image.fromarray(image)
    buffer = io.BytesIO()
    image.save(buffer, format="PNG", optimize=False, compress_level=6)
    return buffer.getvalue()


def write_png(path: str | Path, image: np.ndarray | Image.Image) -> Path:
    return atomic_write_bytes(path, png_bytes(image))


#: The entry time of every zip archive this project writes (the earliest a zip can hold): archives of the
#: same content are then the same bytes, whenever they were written.
FIXED_ZIP_TIME = (1980, 1, 1, 0, 0, 0)


def canonical_zip(path: str | Path, edit: Callable[[str, bytes], bytes] | None = None) -> Path:
    """Rewrite the zip archive ``path`` in place (atomically) with :data:`FIXED_ZIP_TIME` on every entry and
    each entry's bytes passed through ``edit(name, data)``; order, compression and
    permissions stay. Libraries stamp their save time into archives (Keras, Stable-Baselines3): after this,
    two saves of the same content are byte-identical, so DVC sees no new output."""
    path = Path(path)
    with zipfile.ZipFile(path) as archive:
        entries = [(info, archive.read(info.filename)) for info in archive.infolist()]
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        for info, data in entries:
            data = edit(info.filename, data) if edit is not None else data
            fixed = zipfile.ZipInfo(info.filename, date_time=FIXED_ZIP_TIME)
            fixed.compress_type, fixed.external_attr = info.compress_type, info.external_attr
            archive.writestr(fixed, data)
    return atomic_write_bytes(path, buffer.getvalue())


def csv_bytes(header: Sequence[str], rows: Iterable[Sequence]) -> bytes:
    """CSV text (``\\n`` line ends, minimal quoting) of ``header`` and ``rows``; format numbers before."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(rows)
    return buffer.getvalue().encode()


@contextmanager
def staged_folder(out_dir: str | Path, prefix: str | None = None) -> Iterator[Path]:
    """A temporary sibling of ``out_dir`` (named ``prefix`` + random, default ``.<name>.``); on success it
    replaces ``out_dir``, on error (also Ctrl-C) it is removed and ``out_dir`` is left as it was."""
    out_dir = Path(out_dir)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=prefix or f".{out_dir.name}.", dir=out_dir.parent))
    try:
        yield staging
        if out_dir.exists():
            shutil.rmtree(out_dir)
        staging.rename(out_dir)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
