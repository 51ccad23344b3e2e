"""Compilation: an XLA optimisation level chosen from the work, and a persistent cache.

What a person waits for on a small call is XLA compiling the program, not the program running:
the README's ``minimize`` example (IWOA, 10-D, 50 trials x 500 steps) compiled for 2.5 s at
XLA's default level and then ran for 0.09 s. Two levers, both here:

**Optimisation level** (``compile="auto" | "fast" | "full"``, in every compiled entry point,
the experiment and plan files and the CLI). XLA's CPU backend compiles at
``xla_backend_optimization_level`` 3 by default (LLVM -O3). Measured on the 2-core development
CPU (``python benchmarks/latency.py``; fresh process, IWOA on the README example, median of 2):

=========  ===========  ==========================  ===========================================
level      compile (s)  run, README example (s)     run, 5,000 trials F1 30-D x 30 x 500 steps
=========  ===========  ==========================  ===========================================
3 "full"   2.5          0.083                       5.89 s (1.18 ms/trial)
2 "fast"   1.0          0.080                       6.30 s (+12%); PSO +8%
1          1.0          0.079                       6.75 s (+20%); PSO +12%
0          0.57         0.20 (2.4x)                 13.2 s (2.2x), and other rounding
=========  ===========  ==========================  ===========================================

Levels 1-3 give the same numbers on these runs (bit for bit for IWOA; the float rounding of a
few diagnostics reductions can differ); level 0 changes the code enough to change rounding of
the update itself, and chaotic algorithms then follow other trajectories: it is not offered.
"fast" is level 2: as fast to compile as level 1 and faster to run. "full" is level 3.

``"auto"`` estimates the run time at the full level from the work (trials x steps x
population x dimension x the algorithm's relative cost for the population algorithms, x 1.9
in float64; per-kind costs in ``SECONDS_PER_UNIT``, measured here) and compiles "full" when
that estimate is at least ``AUTO_FULL_SECONDS`` (4 s), "fast" below. That is the measured
crossover of one call (``python benchmarks/latency.py``, IWOA on F1 30-D x 30 x 500 steps, in
one process; compile + run, seconds):

=======  ===========  ===========  ================
trials   fast         full         full run saves
=======  ===========  ===========  ================
500      1.38 + 0.69  2.07 + 0.63  0.06 s (9%)
2,000    1.49 + 2.96  2.19 + 2.64  0.32 s (11%)
5,000    1.22 + 9.20  1.82 + 7.78  1.42 s (15%)
=======  ===========  ===========  ================

so fast wins a single call up to about 3,000 trials (4 s of run) and full beyond; in a fresh
process full's extra compile is larger (2.5 s against 1.0 s), which moves the crossover up,
and with the persistent cache a program is compiled once and run many times, which moves it
down: the measured one-process crossover is kept. IWOA at 5,000 trials (estimated 5.9 s)
compiles full; the README example (0.1 s), a Table 4.2 arm of 50 trials (0.8-6 s estimated:
GA and ACO_R in float64 compile full, the others fast) and every plan batch of 50 trials (about
1.7 s) compile fast.

**Persistent cache.** JAX can keep compiled programs on disk, keyed by the program itself
(its StableHLO with locations stripped, so a new Python function object with the same code
hits), the compile options (the level is one), the backend, its version and XLA's flags.
:func:`enable_compilation_cache` turns it on for this process; the CLI does so by default
(``--no-cache`` or ``JIWOA_CACHE_DIR=off`` turns it off). Importing jiwoa never changes JAX's
configuration.

Where it lives: ``$JIWOA_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/jiwoa/xla`` (default
``~/.cache/jiwoa/xla``; ``~/Library/Caches/jiwoa/xla`` on macOS, ``%LOCALAPPDATA%\\jiwoa\\xla``
on Windows). ``jiwoa cache`` prints its location and size, ``jiwoa cache --clear`` empties it;
deleting the folder is always safe. JAX treats the cache as trusted: do not point it at a
folder others can write to.

**Exported programs.** JAX's key is the lowered program, so a warm run still traces and lowers
every program. With the cache on, :meth:`Program.compile` also keeps jiwoa's own programs as
``jax.export`` modules in ``<folder>/exported/`` under a key of the Python values
(:mod:`jiwoa.program_key`, :mod:`jiwoa.program_store`): a later process compiles them without
tracing (``CompileInfo.traced`` False). ``JIWOA_PROGRAM_STORE=off`` or
``enable_compilation_cache(store=False)`` turns that store alone off.
"""

from __future__ import annotations

import dataclasses
import os
import threading
import time
import warnings
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Callable, Iterator

import jax
from jax.experimental.compilation_cache import compilation_cache as cc

from jiwoa import cache_folder, program_store
from jiwoa.cache_folder import ENV_DIR, cache_stats, default_cache_dir

__all__ = ["MODES", "FAST_LEVEL", "FULL_LEVEL", "AUTO_FULL_SECONDS", "SECONDS_PER_UNIT",
           "check_mode", "choose_level", "estimate_seconds", "Program", "CompileInfo",
           "default_cache_dir", "enable_compilation_cache", "cache_dir", "cache_stats",
           "clear_cache", "reporter", "current_reporter", "cache_counts", "compile_count",
           "memory_mappings"]

MODES = ("auto", "fast", "full")
FAST_LEVEL = 2
FULL_LEVEL = 3
AUTO_FULL_SECONDS = 4.0

# Run seconds per unit of work at the full level on the 2-core development CPU (float32):
#   "population": trials x steps x population x dimension. IWOA on F1 30-D, 5,000 trials:
#      5.89 s / 2.25e9 = 2.6e-9, multiplied by RELATIVE_COST of the algorithm and by
#      FLOAT64_COST in float64 (core.batch_work).
#   "plan": trials x steps x population x spline samples. IWOA on plan_2d (50 x 200 x 50 x 128,
#      10 circles): 1.65 s / 6.4e7 = 2.6e-8.
#   "rollout": flights x control steps. 50 flights x 17,537 steps of the outdoor preset:
#      0.46 s / 8.8e5 = 5.2e-7.
SECONDS_PER_UNIT = {"population": 2.6e-9, "plan": 2.6e-8, "rollout": 5.2e-7}
# run time per unit of each algorithm relative to IWOA (benchmarks/RESULTS.md, F1 30-D,
# 5,000 trials, float32: ms per trial 0.98 IWOA, 1.06 WOA, 2.97 PSO, 6.09 GA, 1.60 ABC,
# 7.37 ACO_R, 1.77 IABC, 5.00 IGA; the lattice search from Table 4.2's run times, 2.1x IWOA)
RELATIVE_COST = {"iwoa": 1.0, "woa": 1.1, "pso": 3.0, "ga": 6.2, "abc": 1.6, "aco": 7.5,
                 "iabc": 1.8, "iga": 5.1, "lattice": 2.1}
FLOAT64_COST = 1.9  # IWOA at 4,500 trials: 13.0 s in float64 against 6.85 s in float32


def check_mode(mode: Any, name: str = "compile") -> str:
    """``mode`` if it is one of :data:`MODES`, else a ValueError naming ``name``."""
    if not isinstance(mode, str) or mode not in MODES:
        raise ValueError(f"{name} must be one of {', '.join(repr(m) for m in MODES)}; got "
                         f"{mode!r}")
    return mode


def estimate_seconds(kind: str, units: float) -> float:
    """Expected run seconds at the full level of ``units`` of work of ``kind``."""
    return float(units) * SECONDS_PER_UNIT[kind]


def choose_level(mode: str, kind: str = "population", units: float = 0.0) -> int:
    """The XLA optimisation level for ``mode`` ("fast": 2, "full": 3, "auto": full when the
    estimated run time of ``units`` of ``kind`` work is at least ``AUTO_FULL_SECONDS``)."""
    mode = check_mode(mode)
    if mode == "fast":
        return FAST_LEVEL
    if mode == "full":
        return FULL_LEVEL
    return FULL_LEVEL if estimate_seconds(kind, units) >= AUTO_FULL_SECONDS else FAST_LEVEL


def level_name(level: int) -> str:
    return "full" if level == FULL_LEVEL else "fast" if level == FAST_LEVEL else str(level)


# ----------------------------------------------------------------------------------------------
# Compiled programs


@dataclasses.dataclass(frozen=True)
class CompileInfo:
    """How a program came to be: ``seconds`` of tracing, lowering and compiling (or loading),
    the XLA ``level``, ``source``: "compiled" or "cache" (the XLA program was loaded from the
    persistent cache), and ``traced``: False when the program came from the store of exported
    programs (:mod:`jiwoa.program_store`), so no Python was traced."""

    seconds: float
    level: int
    source: str
    traced: bool = True

    def to_json(self) -> dict:
        return {"compile_seconds": self.seconds, "opt_level": self.level,
                "compile_source": self.source, "compile_traced": self.traced}


_counts = {"hits": 0, "misses": 0, "requests": 0}
_lock = threading.Lock()
_listening = False
# The counts of the compile running in this thread (Program.compile): JAX reports a cache hit
# in the thread that asked for the program, so two compiles in two threads never see each
# other's hits.
_local = threading.local()


def _on_event(event: str, **kwargs) -> None:
    key = {"/jax/compilation_cache/cache_hits": "hits",
           "/jax/compilation_cache/cache_misses": "misses",
           "/jax/compilation_cache/compile_requests_use_cache": "requests"}.get(event)
    if key is not None:
        with _lock:
            _counts[key] += 1
        mine = getattr(_local, "counts", None)
        if mine is not None:
            mine[key] += 1


@contextmanager
def _thread_counts() -> Iterator[dict]:
    """Persistent-cache events of this thread within the block."""
    _listen()
    outer = getattr(_local, "counts", None)
    mine = _local.counts = {"hits": 0, "misses": 0, "requests": 0}
    try:
        yield mine
    finally:
        _local.counts = outer
        if outer is not None:
            for k, v in mine.items():
                outer[k] += v


def _listen() -> None:
    global _listening
    if not _listening:
        jax.monitoring.register_event_listener(_on_event)
        _listening = True


_BUILD_EVENT = "/jax/core/compile/backend_compile_duration"  # XLA compile or cache load
_built = 0


def _on_duration(event: str, duration: float, **kwargs) -> None:
    global _built
    if event == _BUILD_EVENT:
        with _lock:
            _built += 1


jax.monitoring.register_event_duration_secs_listener(_on_duration)


def compile_count() -> int:
    """XLA programs built in this process since jiwoa was imported: compiled, or loaded from
    the persistent cache (JAX's ``backend_compile_duration`` monitoring event, which every
    jitted program, jiwoa's or not, and every eager operation's first call emits).

    Tests use it to show that a call compiled nothing: ``n = compile_count(); f();
    assert compile_count() == n``.
    """
    with _lock:
        return _built


def cache_counts() -> dict:
    """Persistent-cache hits, misses and requests seen in this process since jiwoa first
    compiled a program (JAX's monitoring events)."""
    _listen()
    with _lock:
        return dict(_counts)


# A callback told when a program starts compiling and how it ended: ``hook(label, None)``
# before, ``hook(label, info)`` after. The CLI's progress bars set one (see ``reporter``).
# The hook is per thread: a program compiled ahead in jiwoa.pipeline's background thread does
# not report; the thread that uses it reports it (jiwoa.pipeline.compile).
_hooks = threading.local()


def current_reporter() -> Callable[[str, CompileInfo | None], None] | None:
    """The hook :func:`reporter` installed on this thread, or None."""
    return getattr(_hooks, "hook", None)


@contextmanager
def reporter(hook: Callable[[str, CompileInfo | None], None] | None) -> Iterator[None]:
    """Within the block, ``hook(label, None)`` is called before each compile of a jiwoa
    program and ``hook(label, CompileInfo)`` after it."""
    old, _hooks.hook = current_reporter(), hook
    try:
        yield
    finally:
        _hooks.hook = old


class Program:
    """A pure function jitted once per XLA optimisation level.

    ``Program(fun, static_argnums=...)`` is called as ``program(level, *args)`` (JAX's
    in-memory cache of each level's ``jax.jit`` applies) or compiled ahead of time with
    :meth:`compile`, which also says how long it took and whether it came from the cache.
    """

    def __init__(self, fun: Callable, *, static_argnums: int | tuple[int, ...] = (),
                 name: str | None = None):
        self.fun = fun
        self.static_argnums = ((static_argnums,) if isinstance(static_argnums, int)
                               else tuple(static_argnums))
        self.name = name or getattr(fun, "__name__", "program")
        self._jits: dict[int, Any] = {}

    def at(self, level: int):
        """The ``jax.jit`` of the function at ``level``."""
        jitted = self._jits.get(level)
        if jitted is None:
            jitted = jax.jit(self.fun, static_argnums=self.static_argnums,
                             compiler_options={"xla_backend_optimization_level": int(level)})
            self._jits[level] = jitted
        return jitted

    def __call__(self, level: int, *args):
        return self.at(level)(*args)

    def compile(self, level: int, *args, label: str | None = None):
        """Lower and compile for ``args`` at ``level``: ``(compiled, CompileInfo)``.

        ``compiled`` takes the non-static arguments only. With the persistent cache on, a
        program of jiwoa's own code and values goes through the store of exported programs
        (:mod:`jiwoa.program_store`): found there, it is compiled without tracing. Safe to call
        from several threads at once.
        """
        label = label or self.name
        hook = current_reporter()
        if hook is not None:
            hook(label, None)
        start = time.perf_counter()
        with _thread_counts() as counts:
            stored = program_store.compile_program(self, int(level), args)
            if stored is None:
                compiled, traced = self.at(level).lower(*args).compile(), True
            else:
                compiled, traced = stored
        seconds = time.perf_counter() - start
        source = "cache" if counts["hits"] > 0 else "compiled"
        info = CompileInfo(seconds=seconds, level=int(level), source=source, traced=traced)
        if hook is not None:
            hook(label, info)
        _watch_mappings()
        return compiled, info


# ----------------------------------------------------------------------------------------------
# Memory mappings of a long-lived process
#
# XLA's CPU backend maps every kernel of a compiled program on pages of its own (code, constants,
# data: about 240 mappings for one IWOA study program; a cold ``jiwoa reproduce --quick`` ends
# at about 25,000), and frees them only with the executable, which JAX's jit caches and
# jiwoa.pipeline keep for the life of the process. Linux limits a process's mappings
# (``/proc/sys/vm/max_map_count``, 65,530 by default); past the limit the next mmap fails and
# XLA's compiler crashes the process with a segmentation fault.

WARN_MAPPINGS = 0.75   # of the limit: Program.compile warns once per process past it
_warned_mappings = False


def memory_mappings() -> tuple[int, int] | None:
    """``(mappings this process holds, the system's limit)``, or None where the system does
    not say (not Linux)."""
    try:
        with open("/proc/self/maps", "rb") as f:
            count = sum(1 for _ in f)
    except OSError:
        return None
    try:
        limit = int(Path("/proc/sys/vm/max_map_count").read_text())
    except (OSError, ValueError):
        limit = 65530
    return count, limit


def _watch_mappings() -> None:
    global _warned_mappings
    if _warned_mappings:
        return
    held = memory_mappings()
    if held is not None and held[0] >= WARN_MAPPINGS * held[1]:
        _warned_mappings = True
        warnings.warn(
            f"this process holds {held[0]:,} memory mappings of the {held[1]:,} the system "
            "allows (vm.max_map_count): XLA maps every compiled kernel on pages of its own, and "
            "past the limit the next compile crashes the process. Free the programs no longer "
            "needed with jiwoa.pipeline.release_programs()", RuntimeWarning, stacklevel=3)


# ----------------------------------------------------------------------------------------------
# Persistent cache

def cache_dir() -> Path | None:
    """The persistent cache folder JAX uses in this process, or None when it is off."""
    path = jax.config.jax_compilation_cache_dir
    return Path(path) if path and jax.config.jax_enable_compilation_cache else None


def enable_compilation_cache(path: str | os.PathLike | None = None, *,
                             min_compile_seconds: float = 0.05,
                             store: bool = True) -> Path | None:
    """Keep compiled programs on disk and load them in later processes.

    ``path``: the folder (created if needed); default :func:`default_cache_dir`. Returns the
    folder, or None when ``JIWOA_CACHE_DIR`` turns the cache off and no ``path`` is given.
    Programs that compiled in under ``min_compile_seconds`` are not written (JAX's own
    default is 1 s, which would keep out every program compiled at the fast level).
    ``store``: also keep jiwoa's programs exported in ``<path>/exported`` so that a later
    process compiles them without tracing (:mod:`jiwoa.program_store`; the environment
    variable ``JIWOA_PROGRAM_STORE=off`` turns it off too).

    This sets JAX's process-wide options ``jax_compilation_cache_dir`` and
    ``jax_persistent_cache_min_compile_time_secs``: it is a choice for the whole process, made
    by calling this function (the CLI calls it), never by importing jiwoa.
    """
    if path is None:
        path = default_cache_dir()
        if path is None:
            return None
    path = Path(path).expanduser()
    if not isinstance(min_compile_seconds, (int, float)) or not min_compile_seconds >= 0:
        raise ValueError(f"min_compile_seconds must be a number >= 0; got "
                         f"{min_compile_seconds!r}")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ValueError(f"compilation cache folder {str(path)!r} cannot be created: "
                         f"{err}") from None
    _listen()
    program_store.set_enabled(store)
    current = jax.config.jax_compilation_cache_dir
    if current and Path(current) != path:
        cc.reset_cache()  # JAX opens its cache once per process: reopen at the new folder
    jax.config.update("jax_enable_compilation_cache", True)
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", float(min_compile_seconds))
    return path


def clear_cache(path: str | os.PathLike | None = None) -> dict:
    """Delete every entry of a cache folder (default :func:`default_cache_dir`), the exported
    programs with the XLA ones, and this process's memory of exported programs; returns the
    :func:`cache_stats` it had."""
    stats = cache_folder.clear_cache(path)
    program_store.forget()
    return stats
