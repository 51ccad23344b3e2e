"""Exported programs on disk: a warm run compiles without tracing jiwoa's Python.

With the persistent cache on, JAX still traces and lowers every program before it can look
it up (its cache key is the lowered program): 1.3-4.5 s per large study program on the
development CPU. This store keeps each jiwoa program as a serialized ``jax.export.Exported``
in ``<cache folder>/exported/``, under a key computed from the Python values alone, so a warm
:meth:`jiwoa.compilation.Program.compile` deserializes it and compiles
``jax.jit(exported.call)`` (no jiwoa Python is traced; XLA's persistent cache then supplies the
executable). A cold compile takes the same route (trace, export, serialize, deserialize,
compile ``exported.call``), so the XLA cache key written by the cold run is the one a warm run
computes.

**When.** Only while the persistent cache is on (:func:`jiwoa.enable_compilation_cache`), the
store is not turned off (``JIWOA_PROGRAM_STORE=off``, or ``enable_compilation_cache(...,
store=False)``), jiwoa's files on disk have not changed since this process read them, and
every value the program depends on passes the whitelist of :func:`token`. Anything else (a
user's fitness function, a lambda from outside jiwoa, an object the whitelist does not know,
a tracer, an array sharded over several devices) takes the traced path unchanged.

**Key** (:func:`program_key`): a SHA-256 of

* the digest of jiwoa's files (:func:`source_digest`: every ``.py`` under the package folder
  and ``data/*.json``, with their relative paths), read once when jiwoa is imported;
* Python's version, jax, jaxlib and numpy versions, the store's format number;
* the backend: platform, platform version, first device kind, device and process counts;
* JAX's trace-time configuration (``jax._src.config.trace_context``: x64, dtype and rank
  promotion, threefry partitioning, default matmul precision, ...; an active mesh or axis
  environment refuses) and the default PRNG implementation;
* the XLA level, the program's name, its function and ``static_argnums``;
* a token of the static arguments and of the other arguments' pytree structure, with each
  node's type and static aux data (a ``Problem``'s fitness function, name, optimum, argmin);
* each leaf's shape, dtype, weak type and memory kind (single-device leaves only).

Tokens (:func:`token`) are an explicit whitelist: None, bools, ints, floats (exact hex), complex,
strings, bytes, tuples, lists, dicts and frozensets of tokens, numpy and (concrete) jax arrays
and scalars (dtype, shape and a digest of the bytes), dtypes, the builtin number types, and
from jiwoa's own modules only: enums, NamedTuples, frozen dataclasses (every field), classes,
and functions (module, qualified name, a token of the code object, defaults and the contents
of the closure cells, recursively; the code must come from a file of the package),
``functools.partial`` and bound methods of those. Anything else makes the token None.

**Entries.** ``<key>.jwx``: a magic line, a SHA-256 of the rest, the key again, the output
pytree's structure (pickled ``PyTreeDef``, read back by an unpickler that admits only jaxlib's
``PyTreeDef`` and jiwoa's classes) and the serialized ``Exported``, whose function takes and
returns flat leaves. Written to a temporary file and renamed. An entry that does not read back
whole (damaged, truncated, another format, a key or signature that does not match) is ignored:
the program is traced, compiled and the entry rewritten.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import hashlib
import io
import os
import pickle
import struct
import sys
import tempfile
import threading
import types
from pathlib import Path
from typing import Any, Callable

import jax
import numpy as np

__all__ = ["ENV_STORE", "SUBDIR", "SUFFIX", "PACKAGE_ROOT", "package_files", "source_digest",
           "token", "program_key", "store_dir", "set_enabled", "enabled", "compile_program",
           "StoredProgram", "counts", "forget", "entries"]

ENV_STORE = "JIWOA_PROGRAM_STORE"   # "off" (or 0, no, false, none): the store alone is off
SUBDIR = "exported"
SUFFIX = ".jwx"
FORMAT = 1
MAGIC = b"JIWOA-EXPORTED 1\n"
PACKAGE_ROOT = Path(__file__).resolve().parent
_OFF = ("0", "off", "none", "false", "no")


# ----------------------------------------------------------------------------------------------
# jiwoa's files


def package_files(root: str | os.PathLike) -> list[Path]:
    """The files whose bytes the key depends on: every ``.py`` under ``root`` (not in
    ``__pycache__``) and ``root/data/*.json``, sorted by relative path."""
    root = Path(root)
    files = [p for p in root.rglob("*.py") if "__pycache__" not in p.parts]
    files += list((root / "data").glob("*.json"))
    return sorted((p for p in files if p.is_file()),
                  key=lambda p: p.relative_to(root).as_posix())


def source_digest(root: str | os.PathLike) -> str:
    """SHA-256 (hex) of the relative paths, lengths and bytes of :func:`package_files`."""
    root = Path(root)
    h = hashlib.sha256(b"jiwoa sources\n")
    for path in package_files(root):
        data = path.read_bytes()
        name = path.relative_to(root).as_posix().encode()
        h.update(struct.pack("<QQ", len(name), len(data)))
        h.update(name)
        h.update(data)
    return h.hexdigest()


def _stats(root: Path) -> tuple:
    out = []
    for path in package_files(root):
        st = path.stat()
        out.append((path.relative_to(root).as_posix(), st.st_size, st.st_mtime_ns, st.st_ino))
    return tuple(out)


def _snapshot() -> tuple[str | None, tuple]:
    try:
        before = _stats(PACKAGE_ROOT)
        digest = source_digest(PACKAGE_ROOT)
        if _stats(PACKAGE_ROOT) != before:   # a file changed while it was read
            return None, ()
        return digest, before
    except OSError:
        return None, ()


# Read when jiwoa is imported (jiwoa.compilation imports this module), so the digest describes
# the code this process runs; every use of the store checks that no file changed since.
_DIGEST, _STATS = _snapshot()
_sources_changed = False


def _sources_current() -> bool:
    global _sources_changed
    if _DIGEST is None or _sources_changed:
        return False
    try:
        same = _stats(PACKAGE_ROOT) == _STATS
    except OSError:
        same = False
    if not same:
        _sources_changed = True   # for the rest of the process: its code may be a mix
    return same


# ----------------------------------------------------------------------------------------------
# Tokens


class _Refused(Exception):
    """A value outside the whitelist: no store for this program."""


def _jiwoa_module(name: Any) -> bool:
    return isinstance(name, str) and (name == "jiwoa" or name.startswith("jiwoa."))


def _in_package(filename: str) -> bool:
    try:
        Path(filename).resolve().relative_to(PACKAGE_ROOT)
        return True
    except (ValueError, OSError):
        return False


def _jiwoa_class(cls: type) -> tuple:
    if not _jiwoa_module(getattr(cls, "__module__", None)):
        raise _Refused(f"class {cls!r} is not jiwoa's")
    return (cls.__module__, cls.__qualname__)


def _array_token(arr: np.ndarray) -> tuple:
    if arr.dtype.hasobject:
        raise _Refused("object array")
    data = np.ascontiguousarray(arr)
    return ("nd", arr.dtype.str, tuple(arr.shape), hashlib.sha256(data.tobytes()).hexdigest())


def _code_token(code: types.CodeType, stack: tuple) -> tuple:
    if not _in_package(code.co_filename):
        raise _Refused(f"code of {code.co_name} is not in jiwoa's files")
    consts = tuple(_code_token(c, stack) if isinstance(c, types.CodeType) else _tok(c, stack)
                   for c in code.co_consts)
    return ("code", getattr(code, "co_qualname", code.co_name), code.co_firstlineno,
            code.co_argcount, code.co_posonlyargcount, code.co_kwonlyargcount, code.co_flags,
            hashlib.sha256(code.co_code).hexdigest(), consts, code.co_names, code.co_varnames,
            code.co_freevars, code.co_cellvars)


def _function_token(fn: types.FunctionType, stack: tuple) -> tuple:
    if not _jiwoa_module(fn.__module__):
        raise _Refused(f"function {fn.__qualname__} of module {fn.__module__} is not jiwoa's")
    cells = []
    for cell in fn.__closure__ or ():
        try:
            contents = cell.cell_contents
        except ValueError:   # an empty cell
            cells.append(("empty",))
            continue
        cells.append(_tok(contents, stack))
    return ("fn", fn.__module__, fn.__qualname__, _code_token(fn.__code__, stack),
            _tok(fn.__defaults__, stack), _tok(fn.__kwdefaults__, stack), tuple(cells))


_BUILTIN_TYPES = (int, float, bool, complex, str, bytes, type(None))


def _tok(v: Any, stack: tuple) -> tuple:
    if v is None:
        return ("N",)
    if v is Ellipsis:
        return ("E",)
    t = type(v)
    if t is bool:
        return ("b", v)
    if t is int:
        return ("i", v)
    if t is float:
        return ("f", v.hex())
    if t is complex:
        return ("c", v.real.hex(), v.imag.hex())
    if t is str:
        return ("s", v)
    if t is bytes:
        return ("y", v.hex())
    if any(v is s for s in stack):
        return ("cycle", next(i for i, s in enumerate(stack) if s is v))
    if len(stack) > 64:
        raise _Refused("nested too deeply")
    inner = stack + (v,)
    if isinstance(v, enum.Enum):
        return ("enum",) + _jiwoa_class(t) + (v.name,)
    if isinstance(v, tuple) and hasattr(t, "_fields"):   # a NamedTuple
        return ("nt",) + _jiwoa_class(t) + (tuple(_tok(x, inner) for x in v),)
    if t is tuple:
        return ("t",) + tuple(_tok(x, inner) for x in v)
    if t is list:
        return ("l",) + tuple(_tok(x, inner) for x in v)
    if t is dict:
        items = sorted(((_tok(k, inner), _tok(x, inner)) for k, x in v.items()), key=repr)
        return ("d",) + tuple(items)
    if t is frozenset:
        return ("fs",) + tuple(sorted((_tok(x, inner) for x in v), key=repr))
    if isinstance(v, np.ndarray):
        return _array_token(v)
    if isinstance(v, np.generic):
        return ("ng", v.dtype.str, v.tobytes().hex())
    if isinstance(v, np.dtype):
        return ("dt", v.str)
    if isinstance(v, jax.core.Tracer):
        raise _Refused("a tracer")
    if isinstance(v, jax.Array):
        if jax.dtypes.issubdtype(v.dtype, jax.dtypes.extended):
            raise _Refused("an array of keys")
        return ("ja",) + _array_token(np.asarray(v))[1:]
    if isinstance(v, type):
        if v in _BUILTIN_TYPES:
            return ("cls", "builtins", v.__name__)
        if issubclass(v, np.generic):
            return ("cls", "numpy", v.__name__)
        return ("cls",) + _jiwoa_class(v)
    if dataclasses.is_dataclass(v):
        if not t.__dataclass_params__.frozen:
            raise _Refused(f"{t.__qualname__} is not a frozen dataclass")
        return ("dc",) + _jiwoa_class(t) + tuple(
            (f.name, _tok(getattr(v, f.name), inner)) for f in dataclasses.fields(v))
    if t is types.FunctionType:
        return _function_token(v, inner)
    if t is functools.partial:
        return ("partial", _tok(v.func, inner), _tok(v.args, inner), _tok(v.keywords, inner))
    if t is types.MethodType:
        return ("method", _tok(v.__func__, inner), _tok(v.__self__, inner))
    raise _Refused(f"{t.__module__}.{t.__qualname__} is not on the whitelist")


def token(value: Any) -> str | None:
    """A stable text of ``value`` for the key (the whitelist of the module docstring), or None
    when any part of it is outside the whitelist."""
    try:
        return repr(_tok(value, ()))
    except _Refused:
        return None


def _tree_token(treedef) -> tuple:
    node = treedef.node_data()
    if node is None:
        return ("*",)
    typ, aux = node
    if typ in (tuple, list, dict, type(None)):
        name = ("builtins", typ.__name__)
    else:
        name = _jiwoa_class(typ)
    return ("node", name, _tok(aux, ()), tuple(_tree_token(c) for c in treedef.children()))


def _leaf_token(x: Any) -> tuple:
    if isinstance(x, jax.core.Tracer):
        raise _Refused("a tracer")
    if not isinstance(x, (jax.Array, np.ndarray, np.generic, bool, int, float, complex)):
        raise _Refused(f"a leaf of type {type(x).__qualname__}")
    aval = jax.typeof(x)
    out = ("leaf", tuple(aval.shape), str(aval.dtype), bool(aval.weak_type))
    if isinstance(x, jax.Array):
        sharding = x.sharding
        if len(sharding.device_set) != 1:
            raise _Refused("an array over several devices")
        out += (type(sharding).__name__, str(sharding.memory_kind))
    return out


def _context_value(name: str, value: Any) -> tuple:
    if value is None or isinstance(value, (bool, int, float, str)):
        return (name, repr(value))
    if isinstance(value, enum.Enum):
        return (name, type(value).__qualname__, value.name)
    if isinstance(value, tuple) and not value:
        return (name, "()")
    if type(value).__name__ == "AxisEnv" and not getattr(value, "axis_sizes", True):
        return (name, "no axes")
    raise _Refused(f"trace context {name} = {value!r}")


def _context_token() -> tuple:
    from jax._src import config as jax_config   # JAX's own list of what tracing depends on
    names = jax_config.trace_context_names()
    values = jax_config.trace_context()
    if len(names) != len(values):
        raise _Refused("trace context names and values differ in length")
    out = tuple(_context_value(n, v) for n, v in zip(names, values))
    return out + (("jax_default_prng_impl", str(jax.config.jax_default_prng_impl)),)


@functools.lru_cache(maxsize=8)
def _backend_token(platform: str) -> tuple:
    devices = jax.devices()
    return (platform, str(getattr(devices[0].client, "platform_version", "")),
            devices[0].device_kind, jax.device_count(), jax.process_count())


def _versions() -> tuple:
    import jaxlib
    return (tuple(sys.version_info[:3]), jax.__version__, jaxlib.__version__, np.__version__)


@dataclasses.dataclass(frozen=True)
class _Plan:
    key: str
    statics: tuple       # (index, value) of each static argument
    leaves: list         # the flat non-static leaves
    in_tree: Any         # their PyTreeDef


def _plan(program, level: int, args: tuple) -> _Plan:
    if any(not -len(args) <= i < len(args) for i in program.static_argnums):
        raise _Refused("a static argument number out of range")
    static = sorted({i % len(args) for i in program.static_argnums})
    statics = tuple((i, args[i]) for i in static)
    dynamic = tuple(a for i, a in enumerate(args) if i not in static)
    leaves, in_tree = jax.tree_util.tree_flatten(dynamic)
    parts = ("jiwoa exported program", FORMAT, _DIGEST, _versions(),
             _backend_token(jax.default_backend()), _context_token(), int(level),
             str(program.name), _tok(program.fun, ()), tuple(program.static_argnums),
             _tok(tuple(v for _, v in statics), ()), _tree_token(in_tree),
             tuple(_leaf_token(x) for x in leaves))
    key = hashlib.sha256(repr(parts).encode()).hexdigest()
    return _Plan(key=key, statics=statics, leaves=leaves, in_tree=in_tree)


def program_key(program, level: int, *args) -> str | None:
    """The store's key of ``program.compile(level, *args)`` (hex), or None when the program
    may not use the store (a value outside the whitelist, jiwoa's files changed)."""
    if not _sources_current():
        return None
    try:
        return _plan(program, level, args).key
    except _Refused:
        return None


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
    try:
        import flatbuffers  # noqa: F401  (jax.export serializes with it)
        return True
    except ImportError:
        return False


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
        if _jiwoa_module(module):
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
    in_tree: Any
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


def _load(folder: Path, plan: _Plan, level: int) -> _Entry | None:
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
    return _Entry(exported, plan.in_tree, out_tree, _jit(exported, level))


def _export(program, plan: _Plan, level: int, folder: Path) -> _Entry:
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
    return _Entry(exported, in_tree, out_tree, _jit(exported, level))


def compile_program(program, level: int, args: tuple) -> tuple[StoredProgram, bool] | None:
    """``program.compile``'s work through the store: ``(compiled, traced)``, or None when the
    program may not use it (the caller then lowers and compiles as it always has)."""
    folder = store_dir()
    if folder is None or not _sources_current():
        return None
    try:
        plan = _plan(program, level, args)
    except _Refused:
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
    return StoredProgram(compiled, entry.in_tree, entry.out_tree), traced
