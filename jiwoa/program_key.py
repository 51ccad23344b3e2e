"""The key of a program in the store of exported programs (:mod:`jiwoa.program_store`).

A key is computed from Python values alone, before anything is traced, so it may only depend
on what jiwoa itself defines. :func:`program_key` is a SHA-256 of

* the digest of jiwoa's files (:func:`source_digest`: every ``.py`` under the package folder
  and ``data/*.json``, with their relative paths), read once when jiwoa is imported; if any of
  them changes while the process runs (:func:`sources_current`), the store is off for the rest
  of the process;
* Python's version, jax, jaxlib and numpy versions, the store's format number;
* the backend: platform, platform version, first device kind, device and process counts;
* JAX's trace-time configuration (``jax._src.config.trace_context``: x64, dtype and rank
  promotion, threefry partitioning, default matmul precision, ...; an active mesh or axis
  environment refuses) and the default PRNG implementation;
* the XLA level, the program's name, its function and ``static_argnums``;
* a token of the static arguments and of the other arguments' pytree structure, with each
  node's type and static aux data (a ``Problem``'s fitness function, name, optimum, argmin);
* each leaf's shape, dtype, weak type, sharding type and memory kind (single-device leaves
  only).

Tokens (:func:`token`) are an explicit whitelist: None, bools, ints, floats (exact hex), complex,
strings, bytes, tuples, lists, dicts and frozensets of tokens, numpy and (concrete) jax arrays
and scalars (dtype, shape and a digest of the bytes), dtypes, the builtin number types, and
from jiwoa's own modules only: enums, NamedTuples, frozen dataclasses (every field), classes,
and functions (module, qualified name, a token of the code object, defaults and the contents
of the closure cells, recursively; the code must come from a file of the package),
``functools.partial`` and bound methods of those. Anything else (a user's function, a lambda
from outside jiwoa, JAX's or numpy's functions, an object the whitelist does not know, a
tracer, an array of keys as a constant) makes the token None, and the program is traced as
if there were no store. What is not in the key: the globals a jiwoa function reads at trace
time other than through its module's source (a registry filled at run time, a monkeypatched
module attribute), and environment variables (``JIWOA_DEVICES`` acts through the shardings
of the arguments, which are in the key).

A leaf of the house: it imports nothing from jiwoa.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import hashlib
import os
import struct
import sys
import types
from pathlib import Path
from typing import Any

import jax
import jaxlib
import numpy as np
from jax._src import config as jax_config   # JAX's own list of what tracing depends on

__all__ = ["FORMAT", "PACKAGE_ROOT", "Refused", "Plan", "package_files", "source_digest",
           "sources_current", "isis_jiwoa_module", "token", "make_plan", "program_key"]

FORMAT = 1   # of the key and of the store's entries
PACKAGE_ROOT = Path(__file__).resolve().parent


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


def sources_current() -> bool:
    """Whether jiwoa's files are as this process read them when it imported jiwoa (their
    size, modification time and inode; once they are not, never again in this process)."""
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


class Refused(Exception):
    """A value outside the whitelist (or a state of the process) that forbids a key."""


def is_jiwoa_module(name: Any) -> bool:
    return isinstance(name, str) and (name == "jiwoa" or name.startswith("jiwoa."))


def _in_package(filename: str) -> bool:
    try:
        Path(filename).resolve().relative_to(PACKAGE_ROOT)
        return True
    except (ValueError, OSError):
        return False


def _jiwoa_class(cls: type) -> tuple:
    if not is_jiwoa_module(getattr(cls, "__module__", None)):
        raise Refused(f"class {cls!r} is not jiwoa's")
    return (cls.__module__, cls.__qualname__)


def _array_token(arr: np.ndarray) -> tuple:
    if arr.dtype.hasobject:
        raise Refused("object array")
    data = np.ascontiguousarray(arr)
    return ("nd", arr.dtype.str, tuple(arr.shape), hashlib.sha256(data.tobytes()).hexdigest())


def _code_token(code: types.CodeType, stack: tuple) -> tuple:
    if not _in_package(code.co_filename):
        raise Refused(f"code of {code.co_name} is not in jiwoa's files")
    consts = tuple(_code_token(c, stack) if isinstance(c, types.CodeType) else _tok(c, stack)
                   for c in code.co_consts)
    return ("code", getattr(code, "co_qualname", code.co_name), code.co_firstlineno,
            code.co_argcount, code.co_posonlyargcount, code.co_kwonlyargcount, code.co_flags,
            hashlib.sha256(code.co_code).hexdigest(), consts, code.co_names, code.co_varnames,
            code.co_freevars, code.co_cellvars)


def _function_token(fn: types.FunctionType, stack: tuple) -> tuple:
    if not is_jiwoa_module(fn.__module__):
        raise Refused(f"function {fn.__qualname__} of module {fn.__module__} is not jiwoa's")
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
        raise Refused("nested too deeply")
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
        raise Refused("a tracer")
    if isinstance(v, jax.Array):
        if jax.dtypes.issubdtype(v.dtype, jax.dtypes.extended):
            raise Refused("an array of keys")
        return ("ja",) + _array_token(np.asarray(v))[1:]
    if isinstance(v, type):
        if v in _BUILTIN_TYPES:
            return ("cls", "builtins", v.__name__)
        if issubclass(v, np.generic):
            return ("cls", "numpy", v.__name__)
        return ("cls",) + _jiwoa_class(v)
    if dataclasses.is_dataclass(v):
        if not t.__dataclass_params__.frozen:
            raise Refused(f"{t.__qualname__} is not a frozen dataclass")
        return ("dc",) + _jiwoa_class(t) + tuple(
            (f.name, _tok(getattr(v, f.name), inner)) for f in dataclasses.fields(v))
    if t is types.FunctionType:
        return _function_token(v, inner)
    if t is functools.partial:
        return ("partial", _tok(v.func, inner), _tok(v.args, inner), _tok(v.keywords, inner))
    if t is types.MethodType:
        return ("method", _tok(v.__func__, inner), _tok(v.__self__, inner))
    raise Refused(f"{t.__module__}.{t.__qualname__} is not on the whitelist")


def token(value: Any) -> str | None:
    """A stable text of ``value`` for the key (the whitelist of the module docstring), or None
    when any part of it is outside the whitelist."""
    try:
        return repr(_tok(value, ()))
    except Refused:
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
        raise Refused("a tracer")
    if not isinstance(x, (jax.Array, np.ndarray, np.generic, bool, int, float, complex)):
        raise Refused(f"a leaf of type {type(x).__qualname__}")
    aval = jax.typeof(x)
    out = ("leaf", tuple(aval.shape), str(aval.dtype), bool(aval.weak_type))
    if isinstance(x, jax.Array):
        sharding = x.sharding
        if len(sharding.device_set) != 1:
            raise Refused("an array over several devices")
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
    raise Refused(f"trace context {name} = {value!r}")


def _context_token() -> tuple:
    try:
        names, values = jax_config.trace_context_names(), jax_config.trace_context()
    except Exception as err:   # another JAX: no key
        raise Refused(f"JAX's trace context cannot be read: {err}") from None
    if len(names) != len(values):
        raise Refused("trace context names and values differ in length")
    out = tuple(_context_value(n, v) for n, v in zip(names, values))
    return out + (("jax_default_prng_impl", str(jax.config.jax_default_prng_impl)),)


@functools.lru_cache(maxsize=8)
def _backend_token(platform: str) -> tuple:
    devices = jax.devices()
    return (platform, str(getattr(devices[0].client, "platform_version", "")),
            devices[0].device_kind, jax.device_count(), jax.process_count())


def _versions() -> tuple:
    return (tuple(sys.version_info[:3]), jax.__version__, jaxlib.__version__, np.__version__)


@dataclasses.dataclass(frozen=True)
class Plan:
    """A compile's key and its arguments split as the exported program takes them."""

    key: str
    statics: tuple       # (index, value) of each static argument
    leaves: list         # the flat non-static leaves
    in_tree: Any         # their PyTreeDef


def make_plan(program, level: int, args: tuple) -> Plan:
    """The key of ``program.compile(level, *args)`` and the flat arguments (Refused when a
    value has no token)."""
    if _DIGEST is None:
        raise Refused("jiwoa's files could not be read")
    if any(not -len(args) <= i < len(args) for i in program.static_argnums):
        raise Refused("a static argument number out of range")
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
    return Plan(key=key, statics=statics, leaves=leaves, in_tree=in_tree)


def program_key(program, level: int, *args) -> str | None:
    """The store's key of ``program.compile(level, *args)`` (hex), or None when the program
    may not use the store (a value outside the whitelist, jiwoa's files changed)."""
    if not sources_current():
        return None
    try:
        return make_plan(program, level, args).key
    except Exception:   # Refused, or a JAX without what the key reads: no key
        return None


