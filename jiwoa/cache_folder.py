"""Where the persistent compilation cache lives, and its size: plain paths, no jax.

``jiwoa cache`` (print the folder and its size, ``--clear`` empties it) needs only these, and
answers without importing jax; :mod:`jiwoa.compilation`, which turns the cache on in JAX,
documents the folder and offers the same functions.

The folder: ``$JIWOA_CACHE_DIR`` if set (``off``, ``0``, ``none``, ``false``, ``no`` or empty
turn the cache off), else ``$XDG_CACHE_HOME/jiwoa/xla`` (default ``~/.cache/jiwoa/xla``;
``~/Library/Caches/jiwoa/xla`` on macOS, ``%LOCALAPPDATA%\\jiwoa\\xla`` on Windows). It holds
JAX's compiled XLA programs (files ending ``-cache``) and, in ``exported/``, jiwoa's exported
programs (``*.jwx``, :mod:`jiwoa.program_store`).
"""

from __future__ import annotations

import os
import shutil
import sys
from pathlib import Path

__all__ = ["ENV_DIR", "OFF_VALUES", "EXPORTED_DIR", "EXPORTED_SUFFIX", "default_cache_dir",
           "cache_stats", "clear_cache"]

ENV_DIR = "JIWOA_CACHE_DIR"
OFF_VALUES = ("", "0", "off", "none", "false", "no")
EXPORTED_DIR = "exported"    # jiwoa.program_store.SUBDIR
EXPORTED_SUFFIX = ".jwx"     # jiwoa.program_store.SUFFIX


def default_cache_dir() -> Path | None:
    """Where jiwoa keeps compiled programs (module docstring); None when ``JIWOA_CACHE_DIR``
    says ``off`` (or ``0``, ``none``, ``false``, ``no``, empty)."""
    env = os.environ.get(ENV_DIR)
    if env is not None:
        if env.strip().lower() in OFF_VALUES:
            return None
        return Path(env).expanduser()
    if sys.platform == "darwin":
        base = Path.home() / "Library" / "Caches"
    elif sys.platform.startswith("win"):
        base = Path(os.environ.get("LOCALAPPDATA") or Path.home() / "AppData" / "Local")
    else:
        base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "jiwoa" / "xla"


def cache_stats(path: str | os.PathLike | None = None) -> dict:
    """``{"path", "entries", "exported", "bytes"}`` of a cache folder (default
    :func:`default_cache_dir`): XLA programs, exported programs (``exported/``,
    :mod:`jiwoa.program_store`) and the bytes of every file, both stores together."""
    path = default_cache_dir() if path is None else Path(path)
    if path is None or not path.is_dir():
        return {"path": None if path is None else str(path), "entries": 0, "exported": 0,
                "bytes": 0}
    files = [p for p in path.rglob("*") if p.is_file()]
    exported = path / EXPORTED_DIR
    return {"path": str(path), "entries": sum(1 for p in files if p.name.endswith("-cache")),
            "exported": (len(list(exported.glob("*" + EXPORTED_SUFFIX)))
                         if exported.is_dir() else 0),
            "bytes": sum(p.stat().st_size for p in files)}


def clear_cache(path: str | os.PathLike | None = None) -> dict:
    """Delete every entry of a cache folder (default :func:`default_cache_dir`), the exported
    programs with the XLA ones; returns the :func:`cache_stats` it had. (A process that holds
    exported programs in memory also calls :func:`jiwoa.program_store.forget`:
    :func:`jiwoa.compilation.clear_cache` does both.)"""
    stats = cache_stats(path)
    if stats["path"] is not None and Path(stats["path"]).is_dir():
        shutil.rmtree(stats["path"])
    return stats
