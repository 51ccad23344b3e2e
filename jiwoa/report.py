"""Writers for reports: atomic JSON / text files, Markdown tables, number formatting, metadata."""

from __future__ import annotations

import json
import math
import os
import platform
import sys
import tempfile
from importlib import metadata
from pathlib import Path
from typing import Any, Iterable, Sequence

import jax
import numpy as np
import scipy

from jiwoa.version import __version__

__all__ = ["atomic_write_text", "atomic_write_json", "markdown_table", "fmt", "environment",
           "load_paper_tables"]


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` via a temporary file in the same folder and a rename.

    A reader never sees a half-written file; an interrupted write leaves the old file intact.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def _jsonable(obj: Any):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else None  # JSON has no NaN/inf: written as null
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def atomic_write_json(path: str | os.PathLike, data: Any) -> Path:
    """``atomic_write_text`` of ``data`` as indented JSON (NaN and inf written as null)."""
    return atomic_write_text(path, json.dumps(_jsonable(data), indent=1, allow_nan=False) + "\n")


def fmt(value: Any, digits: int = 3) -> str:
    """A number in the paper's style (``1.234E-05``); ``-`` for None, ``nan`` for NaN."""
    if value is None:
        return "-"
    v = float(value)
    if math.isnan(v):
        return "nan"
    if v == 0:
        return "0"
    return f"{v:.{digits}E}"


def markdown_table(header: Sequence[str], rows: Iterable[Sequence[Any]]) -> str:
    """A GitHub-flavoured Markdown table."""
    lines = ["| " + " | ".join(map(str, header)) + " |",
             "|" + "|".join("---" for _ in header) + "|"]
    for row in rows:
        lines.append("| " + " | ".join(str(c) for c in row) + " |")
    return "\n".join(lines)


def environment() -> dict:
    """Library versions, device, dtype, Python and platform, for every output file."""
    device = jax.devices()[0]
    return {
        "jiwoa": __version__,
        "jax": jax.__version__,
        "jaxlib": _version("jaxlib"),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "device": f"{device.platform}: {getattr(device, 'device_kind', str(device))}",
        "num_devices": jax.device_count(),
        "x64": bool(jax.config.jax_enable_x64),
    }


def _version(package: str) -> str | None:
    try:
        return metadata.version(package)
    except metadata.PackageNotFoundError:
        return None


def load_paper_tables() -> dict:
    """The paper's numbers (Tables 4.1, 4.2, section 6), shipped in ``jiwoa/data``."""
    path = Path(__file__).parent / "data" / "paper_tables.json"
    return json.loads(path.read_text(encoding="utf-8"))
