"""Every module declares ``__all__``, and everything it lists exists (STYLE.md §12)."""

from __future__ import annotations

import importlib
import pkgutil
from types import ModuleType

import pytest

import drivers
import huskyloc


def _modules(package: ModuleType) -> list[str]:
    names = [package.__name__]
    for info in pkgutil.walk_packages(package.__path__, prefix=f"{package.__name__}."):
        if info.name.rsplit(".", 1)[-1] == "__main__":
            continue
        names.append(info.name)
    return sorted(names)


@pytest.mark.parametrize("module_name", _modules(huskyloc) + _modules(drivers))
def test_module_declares_its_public_names(module_name: str) -> None:
    module = importlib.import_module(module_name)
    exported = getattr(module, "__all__", None)
    assert exported is not None, f"{module_name} has no __all__"
    missing = [name for name in exported if not hasattr(module, name)]
    assert not missing, f"{module_name}.__all__ lists missing names {missing}"


def test_drivers_never_import_huskyloc() -> None:
    import ast
    from pathlib import Path

    offenders = []
    for path in Path(drivers.__file__).parent.rglob("*.py"):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                names = [node.module or ""]
            else:
                continue
            if any(n == "huskyloc" or n.startswith("huskyloc.") for n in names):
                offenders.append(str(path))
    assert not offenders, f"drivers/ must not import huskyloc: {offenders}"
