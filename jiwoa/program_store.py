"""Exported programs on disk: a warm run compiles without tracing jiwoa's Python.

With the persistent cache on, JAX still traces and lowers every program before it can look
it up (its cache key is the lowered program): 1.3-4.5 s per large study program on the
development CPU. This store keeps each jiwoa program as a serialized ``jax.export.Exported``
in ``<cache folder>/exported/``, under a key computed from the Python values alone
(:mod:`jiwoa.program_key`), so a warm :meth:`jiwoa.compilation.Program.compile` deserializes
it and compiles ``jax.jit(exported.call)`` at the program's level (no jiwoa Python is traced;
XLA's persistent cache then supplies the executable). A cold compile takes the same route
(trace, export, serialize, deserialize, compile ``exported.call``), so the XLA cache key
written by the cold run is the one a warm run computes, and a warm run hits both stores.

**When.** Only while the persistent cache is on (:func:`jiwoa.enable_compilation_cache`), the
store is not turned off (``JIWOA_PROGRAM_STORE=off``, or ``enable_compilation_cache(...,
store=False)``), jax.export can serialize (the ``flatbuffers`` package), jiwoa's files on disk
have not changed since this process read them, and every value the program depends on has a
key (:func:`jiwoa.program_key.program_key`). Anything else (a user's fitness function, a lambda
from outside jiwoa, an object the whitelist does not know, arguments over several devices, a
program that cannot be exported) takes the traced path unchanged.

**Entries.** ``<key>.jwx``: a magic line, a SHA-256 of the rest, the key again, the output
pytree's structure (pickled ``PyTreeDef``, read back by an unpickler that admits only jaxlib's
``PyTreeDef`` and jiwoa's classes) and the serialized ``Exported``, whose function takes and
returns flat leaves (no custom pytree crosses the export). Written to a temporary file and
renamed. An entry that does not read back whole (damaged, truncated, another format, a key or
signature that does not match) is ignored: the program is traced, compiled and the entry
rewritten. Within a process, an exported program is kept in memory after its first use
(:func:`forget` drops them).

A leaf of the house: it imports only :mod:`jiwoa.program_key`.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import importlib.util
import io
import os
import pickle
import struct
import tempfile
import threading
from pathlib import Path
from typing import Any, Callable

import jax

from jiwoa import program_key
from jiwoa.program_key import Plan

__all__ = ["ENV_STORE", "SUBDIR", "SUFFIX", "store_dir", "set_enabled", "enabled",
           "compile_program", "StoredProgram", "counts", "forget", "entries"]

ENV_STORE = "JIWOA_PROGRAM_STORE"   # "off" (or 0, no, false, none): the store alone is off
SUBDIR = "exported"
SUFFIX = ".jwx"
MAGIC = b"JIWOA-EXPORTED %d\n" % program_key.FORMAT
_OFF = ("0", "off", "none", "false", "no")


# ----------------------------------------------------------------------------------------------
# The store: where, on or off


_enabled = True


def set_enabled(on: bool) -> None:
    """Turn the store on or off for this process (``JIWOA_PROGRAM_STORE=off`` still wins)."""
    global _enabled
    _enabled = bool(on)


def enabled() -> bool:
    """Whether the store may be used (this switch and ``JIWOA_PROGRAM_STORE``)."""
    env = os.environ.get(ENV_STORE)
    return _enabled and not (env is not None and env.strip().lower() in _OFF)


@functools.lru_cache(maxsize=1)
def _serialization_available() -> bool:
    return importlib.util.find_spec("flatbuffers") is not None   # jax.export serializes with it


def store_dir() -> Path | None:
    """``<cache folder>/exported`` when the persistent cache is on and the store may be used;
    else None."""
    if not enabled() or not _serialization_available():
        return None
    path = jax.config.jax_compilation_cache_dir
    if not (path and jax.config.jax_enable_compilation_cache):
        return None
    return Path(path) / SUBDIR


def entries(folder: str | os.PathLike) -> list[Path]:
    """The entry files under a store folder (none if it does not exist)."""
    folder = Path(folder)
    return sorted(folder.glob("*" + SUFFIX)) if folder.is_dir() else []


# ----------------------------------------------------------------------------------------------
# Entries on disk


class _TreeUnpickler(pickle.Unpickler):
    """Reads back a pickled PyTreeDef: jaxlib's PyTreeDef, JAX's default registry and jiwoa's
    classes, nothing else."""

    def find_class(self, module: str, name: str):
        if (module, name) == ("jax._src.tree_util", "default_registry"):
            return jax.tree_util.default_registry
        if name == "PyTreeDef" and module.startswith("jaxlib"):
            return type(jax.tree_util.tree_structure(0))
        if program_key.is_jiwoa_module(module):
            obj = super().find_class(module, name)
            if isinstance(obj, type):
                return obj
        raise pickle.UnpicklingError(f"{module}.{name} is not allowed in a stored tree")


def _tree_bytes(tree) -> bytes | None:
    """The pickled output structure, or None when it does not read back equal."""
    try:
        blob = pickle.dumps(tree, protocol=4)
        return blob if _read_tree(blob) == tree else None
    except Exception:
        return None


def _read_tree(blob: bytes):
    return _TreeUnpickler(io.BytesIO(blob)).load()


def _pack(key: str, tree_blob: bytes, exported_blob: bytes) -> bytes:
    body = b"".join((struct.pack("<QQQ", len(key), len(tree_blob), len(exported_blob)),
                     key.encode(), tree_blob, exported_blob))
    return MAGIC + hashlib.sha256(body).digest() + body


def _unpack(data: bytes, key: str) -> tuple[bytes, bytes]:
    if not data.startswith(MAGIC):
        raise ValueError("not an entry of this format")
    digest, body = data[len(MAGIC):len(MAGIC) + 32], data[len(MAGIC) + 32:]
    if hashlib.sha256(body).digest() != digest:
        raise ValueError("damaged entry")
    n_key, n_tree, n_exp = struct.unpack("<QQQ", body[:24])
    if 24 + n_key + n_tree + n_exp != len(body):
        raise ValueError("entry of the wrong length")
    if body[24:24 + n_key].decode() != key:
        raise ValueError("entry of another key")
    start = 24 + n_key
    return body[start:start + n_tree], body[start + n_tree:]


def _write(folder: Path, key: str, data: bytes) -> bool:
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=".tmp-", suffix=".part")
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(data)
            os.replace(tmp, folder / (key + SUFFIX))
        except BaseException:
            try:
                os.unlink(tmp)
            except OSError:
                pass
            raise
        return True
    except OSError:
        return False


# ----------------------------------------------------------------------------------------------
# Compiling


@dataclasses.dataclass
class _Entry:
    exported: Any          # jax.export.Exported, flat leaves in and out
    out_tree: Any
    jitted: Callable       # jax.jit(exported.call) at the entry's level


class StoredProgram:
    """A compiled exported program called like ``Program.compile``'s result: the non-static
    arguments in, the output pytree out (``compiled`` is the XLA executable of the flat
    leaves; its attributes, e.g. ``as_text``, are this object's)."""

    def __init__(self, compiled, in_tree, out_tree):
        self.compiled = compiled
        self.in_tree = in_tree
        self.out_tree = out_tree

    def __call__(self, *args):
        leaves, tree = jax.tree_util.tree_flatten(args)
        if tree != self.in_tree:
            raise TypeError(f"program compiled for arguments {self.in_tree}, called with "
                            f"{tree}")
        return jax.tree_util.tree_unflatten(self.out_tree, self.compiled(*leaves))

    def __getattr__(self, name):
        return getattr(self.compiled, name)


_memo: dict[str, _Entry | None] = {}   # key -> entry (None: this program does not export)
_memo_lock = threading.Lock()
_counts = {"traced": 0, "loaded": 0, "written": 0, "damaged": 0, "refused": 0}


def counts() -> dict:
    """Store events of this process: programs ``traced`` and exported, ``loaded`` from disk,
    entries ``written``, ``damaged`` entries ignored, programs ``refused`` (outside the
    whitelist or not exportable)."""
    with _memo_lock:
        return dict(_counts)


def _count(name: str) -> None:
    with _memo_lock:
        _counts[name] += 1


def forget() -> None:
    """Drop this process's memory of exported programs: the next compile reads the store."""
    with _memo_lock:
        _memo.clear()


def _jit(exported, level: int):
    return jax.jit(exported.call,
                   compiler_options={"xla_backend_optimization_level": int(level)})


def _load(folder: Path, plan: Plan, level: int) -> _Entry | None:
    path = folder / (plan.key + SUFFIX)
    try:
        data = path.read_bytes()
    except OSError:
        return None
    try:
        tree_blob, exported_blob = _unpack(data, plan.key)
        out_tree = _read_tree(tree_blob)
        exported = jax.export.deserialize(bytearray(exported_blob))
        avals = tuple(jax.typeof(x) for x in plan.leaves)
        if (len(exported.in_avals) != len(avals)
                or any(a.shape != b.shape or a.dtype != b.dtype
                       for a, b in zip(exported.in_avals, avals))
                or len(exported.out_avals) != out_tree.num_leaves):
            raise ValueError("entry of another signature")
    except Exception:
        _count("damaged")
        return None
    _count("loaded")
    return _Entry(exported, out_tree, _jit(exported, level))


def _export(program, plan: Plan, level: int, folder: Path) -> _Entry:
    """Trace and export the program of flat leaves, write its entry, and return the entry of
    the DESERIALIZED export (the module a warm run compiles)."""
    statics, in_tree, fun = dict(plan.statics), plan.in_tree, program.fun
    box = {}

    def flat(*leaves):   # the program of flat leaves: no pytree crosses the export
        dynamic = list(jax.tree_util.tree_unflatten(in_tree, leaves))
        full = [statics[i] if i in statics else dynamic.pop(0)
                for i in range(len(statics) + len(dynamic))]
        out_leaves, box["tree"] = jax.tree_util.tree_flatten(fun(*full))
        return out_leaves

    flat.__name__ = flat.__qualname__ = f"jiwoa_{program.name}"
    exported = jax.export.export(jax.jit(flat))(*plan.leaves)
    blob = exported.serialize()
    out_tree = box["tree"]
    _count("traced")
    tree_blob = _tree_bytes(out_tree)
    if tree_blob is not None and _write(folder, plan.key, _pack(plan.key, tree_blob, blob)):
        _count("written")
    exported = jax.export.deserialize(blob)
    return _Entry(exported, out_tree, _jit(exported, level))


def compile_program(program, level: int, args: tuple) -> tuple[StoredProgram, bool] | None:
    """``program.compile``'s work through the store: ``(compiled, traced)``, or None when the
    program may not use it (the caller then lowers and compiles as it always has)."""
    folder = store_dir()
    if folder is None or not program_key.sources_current():
        return None
    try:
        plan = program_key.make_plan(program, level, args)
    except Exception:   # Refused, or a JAX without what the key reads: the traced path
        _count("refused")
        return None
    with _memo_lock:
        known = plan.key in _memo
        entry = _memo.get(plan.key)
    if known and entry is None:
        return None
    traced = False
    if entry is None:
        entry = _load(folder, plan, level)
    if entry is not None:
        try:
            compiled = entry.jitted.lower(*plan.leaves).compile()
        except Exception:   # an entry that reads back but does not compile: trace anew
            _count("damaged")
            entry = None
    if entry is None:
        try:
            entry = _export(program, plan, level, folder)
        except Exception:   # not exportable (a host callback, an effect): the traced path
            _count("refused")
            with _memo_lock:
                _memo[plan.key] = None
            return None
        traced = True
        compiled = entry.jitted.lower(*plan.leaves).compile()
    with _memo_lock:
        _memo[plan.key] = entry
    # this call's argument tree: equal keys, but its static parts (a Problem's fitness) may be
    # other objects than those of the call that exported the program
    return StoredProgram(compiled, plan.in_tree, entry.out_tree), traced
