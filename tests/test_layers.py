"""Layers one way (docs/architecture.md): every import in every module, at any depth, checked.

| package | may import |
|---|---|
| ``telemetry`` | nothing of ours |
| ``fsw`` | itself only (flight code cannot see the truth, the logs or the simulator) |
| ``config`` | ``fsw``, ``telemetry`` |
| ``replay`` | ``fsw``, ``config``, ``telemetry`` (never ``sim``) |
| ``sim`` | all of the above |

Inside ``fsw`` and ``sim`` the sub-layers run one way too (:data:`SUB_LAYERS`, lowest first):
a module imports only from its own layer or those below it.

No module imports another module's private (``_``-prefixed) names.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
OURS = {"fsw", "config", "sim", "telemetry", "replay"}
ALLOWED = {
    "telemetry": set(),
    "fsw": set(),
    "config": {"fsw", "telemetry"},
    "replay": {"fsw", "config", "telemetry"},
    "sim": {"fsw", "config", "telemetry", "replay"},
}


#: the layers inside a package, lowest first: each a set of paths (a folder or a module)
SUB_LAYERS = {
    "fsw": (
        {"fsw/__init__.py", "fsw/runtime", "fsw/errors.py", "fsw/interfaces.py",
         "fsw/capabilities.py", "fsw/rk4.py", "fsw/weights.py", "fsw/orbital.py",
         "fsw/orbital_native.py"},                   # vocabulary and the process's setup
        {"fsw/native"},                              # the compiled layer's plumbing
        {"fsw/plant.py", "fsw/plant_guard.py"},      # the plant interface
        {"fsw/plants", "fsw/gains"},                 # the models; the offline design
        {"fsw/laws", "fsw/estimation"},              # the control laws; the estimators
        {"fsw/analysis"},                            # closed-loop analyses (need the laws)
        {"fsw/executive"},                           # the flight executive and its parts
        {"fsw/formation"},                           # cooperative flight software
    ),
    "sim": (
        {"sim/__init__.py", "sim/twins.py", "sim/truth", "sim/environment"},
        {"sim/engine"},
        {"sim/studies"},
        {"sim/app"},
    ),
}


def _layer_of(package: str, relative: str) -> int:
    """The index in :data:`SUB_LAYERS` of the module at ``relative`` (a path under the root,
    or a dotted module name turned into one)."""
    for index, members in enumerate(SUB_LAYERS[package]):
        if any(relative == m or relative.startswith(m.rstrip("/") + "/") for m in members):
            return index
    raise AssertionError(f"{relative} is in no layer of {package}: add it to SUB_LAYERS")


def _path_of(module: str) -> str:
    """The repository path a dotted module name is read from (a package: its folder)."""
    path = ROOT / module.replace(".", "/")
    if path.is_dir():
        return str(path.relative_to(ROOT)) + "/__init__.py"
    return str(path.relative_to(ROOT)) + ".py"


def _imports(path: Path):
    """(line, module, names) of every import statement in the file."""
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name, []
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.lineno, node.module, [a.name for a in node.names]


def _modules(package: str):
    return sorted((ROOT / package).rglob("*.py"))


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_packages_import_only_the_layers_below(package):
    bad = []
    for path in _modules(package):
        for line, module, _ in _imports(path):
            top = module.split(".")[0]
            if top in OURS and top != package and top not in ALLOWED[package]:
                bad.append(f"{path.relative_to(ROOT)}:{line} imports {module}")
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("package", sorted(SUB_LAYERS))
def test_the_sub_layers_import_only_their_own_or_those_below(package):
    bad = []
    for path in _modules(package):
        relative = str(path.relative_to(ROOT))
        here = _layer_of(package, relative)
        for line, module, names in _imports(path):
            if module.split(".")[0] != package:
                continue
            targets = [module]
            if not (ROOT / module.replace(".", "/")).with_suffix(".py").exists():
                # ``from fsw.gains import table``: the names may be modules of the package
                targets = [f"{module}.{n}" for n in names
                           if (ROOT / module.replace(".", "/") / f"{n}.py").exists()] or [module]
            for target in targets:
                there = _layer_of(package, _path_of(target))
                if there > here:
                    bad.append(f"{relative}:{line} imports {target} (layer {there} > {here})")
    assert not bad, "\n".join(bad)


def test_every_module_is_in_a_sub_layer():
    for package in SUB_LAYERS:
        for path in _modules(package):
            _layer_of(package, str(path.relative_to(ROOT)))


def test_no_module_imports_another_modules_private_names():
    bad = []
    for package in sorted(OURS) + ["tests", "bench"]:
        for path in _modules(package):
            for line, module, names in _imports(path):
                if module.split(".")[0] not in OURS:
                    continue
                private = [n for n in names if n.startswith("_") and not n.startswith("__")]
                if private:
                    bad.append(f"{path.relative_to(ROOT)}:{line} imports {private} from {module}")
    assert not bad, "\n".join(bad)


def test_the_check_sees_imports_inside_functions(tmp_path):
    probe = tmp_path / "probe.py"
    probe.write_text("def f():\n    from sim.engine.run import run_scenario\n")
    assert [m for _, m, _ in _imports(probe)] == ["sim.engine.run"]
