"""The repository stands alone: its README's two commands are what CI runs, and nothing points
outside it."""

import re
import subprocess
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _readme_commands():
    readme = (ROOT / "README.md").read_text()
    return re.findall(r"^    (python3 -m venv .*)$", readme, flags=re.M)[:2]


def test_ci_runs_the_readme_commands_verbatim():
    main_job, tests = _readme_commands()
    assert "sigmascope reproduce lehman2018" in main_job and "pip install . " in main_job  # the core
    assert tests.endswith("python -m pytest") and ".venv-core/bin/pip install -q ." in tests
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    assert main_job in ci and tests in ci


def test_nothing_points_outside_the_repository():
    listed = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()
    here = Path(__file__).name
    offending = [name for name in listed if name != here and (ROOT / name).suffix in (".py", ".md", ".ipynb", ".toml")
                 and re.search(r"\.\./shared|DESIGN\.md", (ROOT / name).read_text())]
    assert not offending


def test_license_and_python_are_stated():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert project["license"] == "MIT" and (ROOT / "LICENSE").read_text().startswith("MIT License")
    assert project["requires-python"] == ">=3.11" and "Python 3.11 or newer" in (ROOT / "README.md").read_text()


PACKAGE = ("sigmascope", "landscapes", "optimizers", "robustness", "viewer", "hardware", "util")
MODULE_LINES, FUNCTION_LINES = 400, 60  # docs/design.md: small modules, functions that fit a screen


def test_modules_and_functions_stay_small():
    """No module of the package over 400 lines, no function over 60 (its docstring aside): the
    size at which the next person can still read one whole."""
    import ast

    long_modules, long_functions = [], []
    for folder in PACKAGE:
        for path in sorted((ROOT / folder).rglob("*.py")):
            text = path.read_text()
            name = str(path.relative_to(ROOT))
            if text.count("\n") > MODULE_LINES:
                long_modules.append(f"{name}: {text.count(chr(10))} lines")
            for node in ast.walk(ast.parse(text)):
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    first = node.body[0]
                    documented = isinstance(first, ast.Expr) and isinstance(getattr(first, "value", None), ast.Constant)
                    begins = first.end_lineno + 1 if documented and len(node.body) > 1 else node.lineno
                    if node.end_lineno - begins + 1 > FUNCTION_LINES:
                        long_functions.append(f"{name}:{node.lineno} {node.name}: {node.end_lineno - begins + 1} lines")
    assert long_modules == [] and long_functions == []


def _modules() -> dict[str, Path]:
    """Every module of the package by its dotted name, as pyproject.toml's ``package-dir`` maps
    the folders (``landscapes/registry.py`` is ``sigmascope.landscapes.registry``); a package is
    its ``__init__.py``."""
    folders = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-dir"]
    modules = {}
    for dotted, folder in folders.items():
        for path in sorted((ROOT / folder).rglob("*.py")):
            parts = path.relative_to(ROOT / folder).with_suffix("").parts
            parts = parts[:-1] if parts[-1] == "__init__" else parts
            modules.setdefault(".".join((dotted, *parts)), path)  # sigmascope/ does not hold landscapes/
    return modules


def _imported(tree, module: str, is_package: bool, modules) -> set[str]:
    """The package's modules that ``module`` imports anywhere (a lazy import inside a function
    is a dependency all the same), each named as specifically as the import allows: ``from
    sigmascope.landscapes import references`` is the submodule, not the package that holds it, so
    that a package importing its children and a child importing a sibling by the package's name
    is not taken for a circle."""
    import ast

    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative: from the package this module is in (or is)
                package = module.split(".")[: len(module.split(".")) - node.level + is_package]
                base = ".".join(package + ([base] if base else []))
            for alias in node.names:
                found.add(f"{base}.{alias.name}" if f"{base}.{alias.name}" in modules else base)
    # `import sigmascope.a.b` of something not a module of ours (an attribute, another project): its
    # longest prefix that is one of ours, if any.
    resolved = set()
    for name in found:
        while name and name not in modules:
            name = name.rpartition(".")[0]
        if name and name != module:
            resolved.add(name)
    return resolved


def _import_graph() -> dict[str, set[str]]:
    import ast

    modules = _modules()
    return {module: _imported(ast.parse(path.read_text()), module, path.name == "__init__.py", modules)
            for module, path in modules.items()}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm, without
    recursion: the graph has a few hundred modules), each sorted, in sorted order."""
    index, low, on_stack, stack, components = {}, {}, set(), [], []
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is None:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[node])
                if low[node] == index[node]:
                    component = []
                    while True:
                        member = stack.pop()
                        on_stack.discard(member)
                        component.append(member)
                        if member == node:
                            break
                    if len(component) > 1:
                        components.append(sorted(component))
            elif child not in index:
                index[child] = low[child] = len(index)
                stack.append(child)
                on_stack.add(child)
                work.append((child, iter(sorted(graph[child]))))
            elif child in on_stack:
                low[node] = min(low[node], index[child])
    return sorted(components)


# The import circles the package has: none (the last one, hardware.control <-> hardware.driver,
# ended with control.Rig, a Protocol of what the control loops use).
KNOWN_CYCLES = []


def test_no_module_imports_itself_in_a_circle():
    """No import circle among the package's modules: a circle works only in the order its
    modules happen to be imported in, and it makes two modules one that neither says it is."""
    cycles = _cycles(_import_graph())
    shown = "\n".join(" <-> ".join(cycle) for cycle in cycles)
    assert cycles == KNOWN_CYCLES, f"import circles (KNOWN_CYCLES lists the known ones):\n{shown}"
