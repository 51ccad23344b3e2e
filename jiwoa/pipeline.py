"""Compiled programs shared within a process, and compiled ahead while others run.

A study knows the programs it will need; compiling is mostly one core's work (XLA's compiler)
and so is running a CPU program of jiwoa's batch sizes, so on a machine with two cores or more
the next program can compile while the current one runs. :func:`prefetch` queues a program for
the background compiler thread; :func:`compile` returns it (waiting if the thread is on it,
compiling it on the calling thread if the thread has not started it yet), and every program
compiled once in the process is kept, so a later study with the same program (the same
:class:`jiwoa.compilation.Program`, level, static arguments, argument tree and shapes) reuses it
without lowering it again.

The key of an entry: the program object, the XLA level, the static arguments (by equality:
jiwoa's configs are frozen, hashable values) and, for the other arguments, the pytree
structure (its static parts by equality too: a Problem's fitness function by identity) and
every leaf's shape, dtype, weak type and sharding. JAX's x64 switch is thread-local: a program
queued inside ``jax.enable_x64(True)`` is traced with it on in the compiler thread.

``JIWOA_PREFETCH=0`` turns the background thread off (programs then compile when needed, on the
calling thread; the sharing within the process stays).

:func:`cancel` drops every queued program and waits for the one being compiled, so nothing
compiles behind a caller's back after it: a study that fails or is interrupted cancels, and so
does :func:`clear` and the interpreter's exit (a daemon thread still inside XLA's compiler when
Python tears down can crash the process).
"""

from __future__ import annotations

import atexit
import dataclasses
import gc
import os
import queue
import threading
import time
from typing import Any

import jax
import numpy as np

from jiwoa import compilation

__all__ = ["compile", "prefetch", "enabled", "cancel", "clear", "release_programs", "stats"]

_OFF = ("0", "off", "no", "false")


def enabled() -> bool:
    """Whether :func:`prefetch` compiles in a background thread (``JIWOA_PREFETCH``)."""
    return os.environ.get("JIWOA_PREFETCH", "1").strip().lower() not in _OFF


@dataclasses.dataclass
class _Entry:
    program: compilation.Program
    level: int
    args: tuple
    label: str
    x64: bool
    state: str = "queued"  # queued -> running -> done, or queued -> cancelled
    result: Any = None
    error: BaseException | None = None
    done: threading.Event = dataclasses.field(default_factory=threading.Event)
    used: bool = False


_lock = threading.Lock()
_entries: dict[Any, _Entry] = {}
_queue: "queue.Queue[_Entry]" = queue.Queue()
_worker: threading.Thread | None = None
_stats = {"compiled": 0, "shared": 0, "ahead": 0, "waited_s": 0.0, "cancelled": 0}


def _aval(leaf: Any) -> tuple:
    sharding = getattr(leaf, "sharding", None) if isinstance(leaf, jax.Array) else None
    dtype = getattr(leaf, "dtype", None)
    return (tuple(np.shape(leaf)), str(dtype if dtype is not None else np.asarray(leaf).dtype),
            bool(getattr(leaf, "weak_type", False)), sharding)


def _key(program: compilation.Program, level: int, args: tuple) -> Any:
    static = tuple(args[i] for i in program.static_argnums)
    dynamic = [a for i, a in enumerate(args) if i not in program.static_argnums]
    leaves, treedef = jax.tree_util.tree_flatten(dynamic)
    return (id(program), int(level), static, treedef, tuple(_aval(x) for x in leaves))


def _build(entry: _Entry) -> None:
    """Compile ``entry`` on this thread (its x64 setting) and record the outcome."""
    try:
        with jax.enable_x64(entry.x64):
            entry.result = entry.program.compile(entry.level, *entry.args, label=entry.label)
    except BaseException as err:  # noqa: BLE001 - handed to the thread that needs the program
        entry.error = err
    finally:
        with _lock:
            entry.state = "done"
            _stats["compiled"] += 1
        entry.done.set()


def _work() -> None:
    while True:
        entry = _queue.get()
        with _lock:
            if entry.state != "queued":   # taken by the thread that needed it first
                continue
            entry.state = "running"
            _stats["ahead"] += 1
        _build(entry)


def _start_worker() -> None:
    global _worker
    if _worker is None or not _worker.is_alive():
        _worker = threading.Thread(target=_work, name="jiwoa-compile-ahead", daemon=True)
        _worker.start()


def _entry(program, level, args, label) -> tuple[_Entry, bool]:
    key = _key(program, level, args)
    with _lock:
        entry = _entries.get(key)
        if entry is not None:
            return entry, False
        entry = _Entry(program, int(level), tuple(args), label or program.name,
                       bool(jax.config.jax_enable_x64))
        _entries[key] = entry
        return entry, True


def prefetch(program: compilation.Program, level: int, *args, label: str | None = None) -> None:
    """Queue ``program`` at ``level`` for ``args`` (as :meth:`Program.compile` takes them) on
    the background compiler; a no-op when it is queued or compiled already, or when
    ``JIWOA_PREFETCH=0`` (then it compiles when :func:`compile` asks for it)."""
    if not enabled():
        return
    entry, new = _entry(program, level, args, label)
    if new:
        _start_worker()
        _queue.put(entry)


def compile(program: compilation.Program, level: int, *args, label: str | None = None):
    """``(compiled, CompileInfo)`` of ``program`` at ``level`` for ``args``, like
    :meth:`jiwoa.compilation.Program.compile`, shared within the process.

    A program already compiled in this process comes back at once with ``source="shared"``
    and ``seconds`` 0; one the background thread is compiling is waited for (``seconds`` is
    then the wait); one still queued is compiled here."""
    entry, _ = _entry(program, level, args, label)
    with _lock:
        mine = entry.state in ("queued", "cancelled")
        if mine:
            entry.state = "running"
        first_use = not entry.used
        entry.used = True
    if mine:
        _build(entry)
    else:
        start = time.perf_counter()
        hook = compilation.current_reporter()
        if hook is not None and not entry.done.is_set():
            hook(label or entry.label, None)
        entry.done.wait()
        waited = time.perf_counter() - start
        with _lock:
            _stats["waited_s"] += waited
            _stats["shared"] += 0 if first_use else 1
    if entry.error is not None:
        raise entry.error
    compiled, info = entry.result
    if mine:
        return compiled, info
    if first_use:   # compiled ahead for this call: its CompileInfo is the compile's own
        hook = compilation.current_reporter()
        if hook is not None:
            hook(label or entry.label, info)
        return compiled, info
    return compiled, dataclasses.replace(info, seconds=0.0, source="shared")


def cancel() -> int:
    """Drop every program still queued for the background compiler (a later :func:`compile`
    of one compiles it on the calling thread) and wait for the one it is compiling; returns
    how many were dropped."""
    with _lock:
        dropped = [k for k, e in _entries.items() if e.state == "queued"]
        running = [e for e in _entries.values() if e.state == "running"]
        for k in dropped:
            _entries.pop(k).state = "cancelled"
        _stats["cancelled"] += len(dropped)
    for entry in running:
        entry.done.wait()
    return len(dropped)


def clear() -> None:
    """Cancel what is queued (:func:`cancel`) and forget every program compiled in this
    process (tests; frees their executables)."""
    cancel()
    with _lock:
        _entries.clear()


def release_programs() -> None:
    """Forget every program compiled in this process (this module's shared programs and JAX's
    jit caches) so that their executables and memory mappings are freed
    (:func:`jiwoa.compilation.memory_mappings`); a later call compiles again, or loads from
    the persistent cache. For notebooks and scripts that run many different studies in one
    process."""
    clear()
    jax.clear_caches()
    gc.collect()


atexit.register(cancel)


def stats() -> dict:
    """Counts of this process: programs ``compiled`` (here or ahead), compiled ``ahead`` by
    the background thread, reuses (``shared``), and seconds waited for the thread."""
    with _lock:
        return dict(_stats, entries=len(_entries))
