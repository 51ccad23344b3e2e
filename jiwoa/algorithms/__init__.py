"""The algorithm registry: ``names()``, ``get(name)``, ``register(spec)``, ``label(name)``.

A spec may carry ``aliases``: old names that keep working in ``get`` and in experiment files
(``"astar"`` is the lattice search's old name).

Every registered algorithm is an :class:`AlgorithmSpec` whose ``make(population_size,
num_steps, **config)`` returns an :class:`jiwoa.Optimizer`; the conformance tests run over all
of them.
"""

from __future__ import annotations

from jiwoa.algorithms import abc, aco, cmaes, de, ga, iabc, iga, iwoa, lattice, pso, shade, woa
from jiwoa.algorithms._spec import AlgorithmSpec, Range

__all__ = ["AlgorithmSpec", "Range", "names", "get", "register", "label", "canonical",
           "is_known", "iwoa", "woa", "pso", "ga", "abc", "aco", "lattice", "iabc", "iga",
           "cmaes", "de", "shade"]

_REGISTRY: dict[str, AlgorithmSpec] = {}
_ALIASES: dict[str, str] = {}


def register(spec: AlgorithmSpec) -> AlgorithmSpec:
    """Add ``spec`` under ``spec.name`` (lower case); a taken name raises ValueError."""
    name = spec.name.lower()
    for n in (name, *(a.lower() for a in spec.aliases)):
        taken = _REGISTRY.get(n) or _REGISTRY.get(_ALIASES.get(n, ""))
        if taken is not None and taken is not spec:
            raise ValueError(f"an algorithm named {n!r} is already registered")
    _REGISTRY[name] = spec
    for alias in spec.aliases:
        _ALIASES[alias.lower()] = name
    return spec


def names() -> tuple[str, ...]:
    """Registered algorithm names, in registration order."""
    return tuple(_REGISTRY)


def canonical(name: str) -> str:
    """The registry name of ``name`` (case-insensitive; an alias gives its algorithm's name);
    unknown names raise ValueError listing the accepted ones."""
    key = name.lower() if isinstance(name, str) else None
    key = _ALIASES.get(key, key)
    if key not in _REGISTRY:
        accepted = ", ".join(names())
        aliases = ", ".join(f"{a} = {n}" for a, n in _ALIASES.items())
        raise ValueError(f"unknown algorithm {name!r}; accepted: {accepted}"
                         + (f" (aliases: {aliases})" if aliases else ""))
    return key


def get(name: str) -> AlgorithmSpec:
    """The spec of algorithm ``name`` (case-insensitive, aliases accepted); unknown names
    raise ValueError."""
    return _REGISTRY[canonical(name)]


def label(name: str) -> str:
    """The report label of algorithm ``name`` (``IWOA``, ``A*``, ...)."""
    return get(name).label


def is_known(name: str) -> bool:
    """True when ``name`` is a registered algorithm or alias."""
    return isinstance(name, str) and _ALIASES.get(name.lower(), name.lower()) in _REGISTRY


# Table 4.2's seven algorithms, then the improved baselines of the path-planning study (section 6)
for _module in (iwoa, woa, pso, ga, abc, aco, lattice, iabc, iga):
    register(_module.SPEC)
# general-purpose solvers beyond the paper (the BBOB yardstick)
for _module in (cmaes, de, shade):
    register(_module.SPEC)
