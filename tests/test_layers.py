"""Layers one way (docs/architecture.md): every import in every module, at any depth, checked.

| package | may import |
|---|---|
| ``telemetry`` | nothing of ours |
| ``fsw`` | itself only (flight code cannot see the truth, the logs or the simulator) |
| ``config`` | ``fsw``, ``telemetry`` |
| ``replay`` | ``fsw``, ``config``, ``telemetry`` (never ``sim``) |
| ``sim`` | all of the above |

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
