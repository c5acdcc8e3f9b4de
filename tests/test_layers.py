"""Imports point downward only: the layer table of docs/ARCHITECTURE.md, enforced."""

import ast
from pathlib import Path

import lmsel

LAYERS = {
    "lmsel.errors": 0,
    "lmsel.engines": 0,
    "lmsel.features": 0,
    "lmsel.angles": 0,
    "lmsel.config": 0,
    "lmsel.seeding": 0,
    "lmsel.io": 0,
    "lmsel.progress": 0,
    "lmsel.student_t": 0,
    "lmsel.world": 1,
    "lmsel.slam": 2,
    "lmsel.tasks": 3,
    "lmsel.selectors": 4,
    "lmsel.learning": 5,
    "lmsel.compression": 5,
    "lmsel.data": 0,
    "lmsel.exact": 6,
    "lmsel.exact.selectors": 6,
    "lmsel.codegen": 6,
    "lmsel.native": 6,
    "lmsel.evaluation": 7,
    "lmsel.gym": 7,
    "lmsel.reproduce": 7,
    "lmsel.cli": 8,
    "lmsel.__main__": 8,
}


def layer_of(module: str) -> int:
    parts = module.split(".")
    for end in range(len(parts), 0, -1):
        prefix = ".".join(parts[:end])
        if prefix in LAYERS:
            return LAYERS[prefix]
    raise AssertionError(f"{module} is in no layer: add it to LAYERS and ARCHITECTURE.md")


def test_imports_point_downward():
    root = Path(lmsel.__file__).parent
    codegen = root.parent / "codegen"  # installed as lmsel.codegen
    violations = []
    paths = [(p, root.parent) for p in sorted(root.rglob("*.py"))]
    paths += [(p, None) for p in sorted(codegen.rglob("*.py"))]
    for path, base in paths:
        if base is None:
            module = "lmsel.codegen." + ".".join(path.relative_to(codegen).with_suffix("").parts)
        else:
            module = ".".join(path.relative_to(base).with_suffix("").parts)
        module = module.removesuffix(".__init__")
        if module == "lmsel":
            continue
        own = layer_of(module)
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [node.module]
            for name in names:
                if name.startswith("lmsel.") and layer_of(name) > own:
                    violations.append(
                        f"{module} (layer {own}) imports {name} (layer {layer_of(name)})"
                    )
    assert not violations, "\n".join(violations)
