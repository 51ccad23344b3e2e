"""The structure of the package (docs/design.md, "The house"), checked from the source text.

No import circle, no function-level import (but the declared ``DEFERRED_IMPORTS``), every
import to the same or a lower layer, no
import of another package's private name, modules under 450 lines unless they say why, every
algorithm module exporting the same names, and no reference to files outside the repository.
Pure AST work: nothing is imported, nothing compiled.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "jiwoa"
MAX_LINES = 450

# layer of every module (docs/design.md); a module may import from its own layer or below
LAYERS = {
    "jiwoa.ops.random": 0, "jiwoa.ops.sorting": 0, "jiwoa.numerics": 0, "jiwoa.sharding": 0, "jiwoa.compilation": 0,
    "jiwoa.program_key": 0, "jiwoa.program_store": 0,
    "jiwoa.chaos": 0, "jiwoa.schedules": 0, "jiwoa.analysis": 0, "jiwoa.report": 0,
    "jiwoa.version": 0, "jiwoa.problems.functions": 0, "jiwoa.ops": 0, "jiwoa.catalog": 0,
    "jiwoa.cache_folder": 0,
    "jiwoa.keys": 1, "jiwoa.pipeline": 1,
    "jiwoa.core": 2, "jiwoa.ask_tell": 2, "jiwoa.objective": 2,
    "jiwoa.ops.population": 3, "jiwoa.ops.whale": 3, "jiwoa.ops.genetic": 3,
    "jiwoa.ops.bees": 3, "jiwoa.algorithms": 3, "jiwoa.problems": 3,
    "jiwoa.host": 3, "jiwoa.stopping": 3,
    "jiwoa.api": 4, "jiwoa.result": 4,
    "jiwoa.uav": 5,
    "jiwoa.dynamics": 6, "jiwoa.plotting": 6,
    "jiwoa.experiments": 7,
    "jiwoa.cli": 8, "jiwoa.cli_commands": 8, "jiwoa": 9,
}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


MODULES = {_module_name(p): p for p in sorted(PKG.rglob("*.py"))}
TREES = {name: ast.parse(path.read_text(), str(path)) for name, path in MODULES.items()}


def _layer(module: str) -> int:
    probe = module
    while probe:
        if probe in LAYERS:
            return LAYERS[probe]
        probe = probe.rpartition(".")[0]
    raise AssertionError(f"{module} has no layer in tests/test_house.py (docs/design.md)")


def _package(module: str) -> str:
    return module if MODULES[module].name == "__init__.py" else module.rpartition(".")[0]


def _resolve(module: str, node: ast.ImportFrom | ast.Import):
    """(target module, imported name or None, alias) for every jiwoa module an import
    statement reaches; a name that is itself a module is resolved to it."""
    out = []
    if isinstance(node, ast.Import):
        for alias in node.names:
            if alias.name.split(".")[0] == "jiwoa":
                out.append((alias.name, None, alias))
        return out
    base = node.module or ""
    if node.level:
        pkg = _package(module).split(".")
        pkg = pkg[:len(pkg) - node.level + 1]
        base = ".".join(pkg + ([base] if base else []))
    if base.split(".")[0] != "jiwoa":
        return out
    for alias in node.names:
        sub = f"{base}.{alias.name}"
        out.append((sub, None, alias) if sub in MODULES else (base, alias.name, alias))
    return out


def _imports(module: str):
    """Every (node, target, name, alias) of a module's jiwoa imports."""
    for node in ast.walk(TREES[module]):
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            for target, name, alias in _resolve(module, node):
                yield node, target, name, alias


# The declared exceptions to "no function-level import" (docs/design.md, "The house"): the
# command line answers --help, --version, `jiwoa cache` and argument errors without importing
# jax (tests/test_cli_start.py). Each entry is "module:function" -> (the modules it may import,
# None where the name is computed, and why). Nothing else in the package imports inside a
# function or block, by an import statement or by importlib.import_module / __import__.
DEFERRED_IMPORTS = {
    "jiwoa.cli:main": (
        ("jiwoa.cli_commands",),
        "the command line's lazy dispatch: the parser, the argument checks and `jiwoa cache` "
        "are plain Python; the commands that run work (jiwoa.cli_commands, which brings jax, "
        "NumPy, matplotlib and tqdm) are imported when one runs"),
    "jiwoa:__getattr__": (
        None,
        "the package's public names load on first use (PEP 562): Python imports jiwoa/"
        "__init__.py before jiwoa.cli, so an eager `import jax` here would make every command "
        "line start import it"),
    "jiwoa.result:MinimizeResult.plot": (
        ("matplotlib.pyplot",),
        "matplotlib only when a plot is drawn: 0.3-0.4 s, and it must not pick a backend for "
        "a notebook (jiwoa/result.py)"),
}


def _deferred_imports(tree: ast.Module):
    """(enclosing function as "Class.function" or "<module>", line, imported module or None)
    of every import that is not a top-level statement: import statements inside a function or
    block, and every importlib.import_module / __import__ call."""
    out = []

    def literal(call):
        arg = call.args[0] if call.args else None
        return arg.value if isinstance(arg, ast.Constant) and isinstance(arg.value, str) else None

    def visit(node, scope):
        for child in ast.iter_child_nodes(node):
            inner = scope
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                inner = child.name if scope == "<module>" else f"{scope}.{child.name}"
            if isinstance(child, ast.Import):
                out.extend((scope, child.lineno, a.name) for a in child.names)
            elif isinstance(child, ast.ImportFrom):
                base = "." * child.level + (child.module or "")
                out.extend((scope, child.lineno, f"{base}.{a.name}") for a in child.names)
            elif isinstance(child, ast.Call):
                func = child.func
                name = (func.attr if isinstance(func, ast.Attribute) else
                        func.id if isinstance(func, ast.Name) else None)
                if name in ("import_module", "__import__"):
                    out.append((scope, child.lineno, literal(child)))
            visit(child, inner)

    for stmt in tree.body:   # the top-level import statements are the rule
        if not isinstance(stmt, (ast.Import, ast.ImportFrom)):
            visit(ast.Module(body=[stmt], type_ignores=[]), "<module>")
    return out


def test_no_function_level_imports():
    lazy, found = [], set()
    for module, tree in TREES.items():
        for scope, line, target in _deferred_imports(tree):
            site = f"{module}:{scope}"
            allowed = DEFERRED_IMPORTS.get(site)
            if allowed is not None and (allowed[0] is None or target in allowed[0]):
                found.add(site)
                continue
            lazy.append(f"{module}:{line} ({scope}) imports {target}")
    assert not lazy, f"imports inside functions or blocks: {lazy}"
    assert found == set(DEFERRED_IMPORTS), \
        f"declared deferred imports that are gone: {sorted(set(DEFERRED_IMPORTS) - found)}"


def test_no_import_circle():
    graph = {m: sorted({t for _, t, _, _ in _imports(m) if t in MODULES and t != m})
             for m in MODULES}
    # Tarjan's strongly connected components
    index, low, stack, on, cycles, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on.discard(w)
                component.append(w)
                if w == v:
                    break
            # a package and the submodules it re-exports form no circle by themselves: a
            # submodule importing its own package's __init__ is what would close one
            if len(component) > 1:
                cycles.append(sorted(component))

    for v in graph:
        if v not in index:
            visit(v)
    assert not cycles, f"import circles: {cycles}"


def test_imports_go_to_the_same_or_a_lower_layer():
    upward = []
    for module in MODULES:
        for node, target, _, _ in _imports(module):
            if target in MODULES and _layer(target) > _layer(module):
                upward.append(f"{module}:{node.lineno} -> {target}")
    assert not upward, f"imports from a higher layer: {upward}"


def test_no_private_name_of_another_package():
    found = []
    for module, tree in TREES.items():
        bound = {}   # local name -> jiwoa module it refers to
        for node, target, name, alias in _imports(module):
            if name is not None and name.startswith("_") and not name.startswith("__") \
                    and _package(target) != _package(module):
                found.append(f"{module}:{node.lineno} imports {target}.{name}")
            if target in MODULES and name is None:
                if isinstance(node, ast.Import) and not alias.asname:
                    continue   # `import jiwoa.x` binds `jiwoa`
                bound[alias.asname or alias.name.split(".")[-1]] = target
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                    and node.value.id in bound and node.attr.startswith("_")
                    and not node.attr.startswith("__")
                    and _package(bound[node.value.id]) != _package(module)):
                found.append(f"{module}:{node.lineno} uses {bound[node.value.id]}.{node.attr}")
    assert not found, found


def test_modules_are_short_or_say_why():
    long = []
    for module, path in MODULES.items():
        n = len(path.read_text().splitlines())
        doc = ast.get_docstring(TREES[module]) or ""
        if n > MAX_LINES and "Longer than 450 lines" not in doc:
            long.append(f"{module} ({n} lines)")
    assert not long, f"modules over {MAX_LINES} lines without a reason at the top: {long}"


ALGORITHM_MODULES = sorted(m for m in MODULES if m.startswith("jiwoa.algorithms.")
                           and not m.rpartition(".")[2].startswith("_"))


@pytest.mark.parametrize("module", ALGORITHM_MODULES)
def test_every_algorithm_module_exports_the_same_names(module):
    tree = TREES[module]
    exported = next(ast.literal_eval(n.value) for n in tree.body if isinstance(n, ast.Assign)
                    and any(getattr(t, "id", None) == "__all__" for t in n.targets))
    for name in ("Config", "Params", "State", "StepInfo", "init", "step", "SPEC", "make"):
        assert name in exported, f"{module} does not export {name}"


def test_the_repository_refers_to_nothing_outside_itself():
    pattern = re.compile(r"DESIGN\.md|\.\./shared|(?<![\w/.-])shared/")
    found = []
    for path in ROOT.rglob("*"):
        rel = path.relative_to(ROOT)
        if (not path.is_file() or rel.parts[0].startswith(".") or "venv" in rel.parts[0]
                or rel.parts[0] in {"build", "dist"} or "egg-info" in str(rel)
                or "__pycache__" in rel.parts or path.suffix not in
                {".py", ".md", ".toml", ".ipynb", ".txt", ".cfg", ".json", ".yaml", ".yml", ""}):
            continue
        if path == Path(__file__).resolve():
            continue
        text = path.read_text(errors="replace")
        for m in pattern.finditer(text):
            found.append(f"{rel}:{text.count(chr(10), 0, m.start()) + 1}: {m.group(0)}")
    assert not found, found
