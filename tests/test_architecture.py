"""The package's layers (docs/architecture.md): every import, at the top of a module or inside a
function, runs from a higher layer to a lower one or within one, never upwards."""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).parent.parent / "src" / "advdrive"

# lowest first; a module's layer is that of its longest matching prefix
LAYERS = [
    ("config", ["advdrive.config", "advdrive.settings", "advdrive.seeds", "advdrive.files", "advdrive.locks",
                "advdrive.ledger", "advdrive.provenance", "advdrive.pretrained", "advdrive.arguments"]),
    ("sim", ["advdrive.sim"]),
    ("planners", ["advdrive.planners"]),
    ("env, options", ["advdrive.env", "advdrive.vector", "advdrive.viewer", "advdrive.options", "advdrive.decisions",
                      "advdrive.episodes", "advdrive.stats"]),
    ("agents", ["advdrive.agents"]),
    ("evaluation", ["advdrive.evaluation"]),
    ("registry", ["advdrive.policies", "advdrive.selection"]),
    ("experiment, sweep, media, human", ["advdrive.experiment", "advdrive.claims", "advdrive.across", "advdrive.curves",
                                         "advdrive.sweep",
                                         "advdrive.media",
                                         "advdrive.human", "advdrive.research"]),
    ("cli", ["advdrive.cli", "advdrive.sweep.cli", "advdrive.media.cli", "advdrive.human.cli",
             "advdrive.sweep.__main__"]),
    ("the package's face", ["advdrive"]),  # __init__: registers the env ids, re-exports; nothing imports it
]


def layer_of(module: str) -> int:
    best, layer = -1, None
    for i, (_, prefixes) in enumerate(LAYERS):
        for prefix in prefixes:
            if (module == prefix or module.startswith(prefix + ".")) and len(prefix) > best:
                best, layer = len(prefix), i
    assert layer is not None, f"{module} is in no layer of docs/architecture.md"
    return layer


def modules() -> dict[str, Path]:
    out = {}
    for path in PACKAGE.rglob("*.py"):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return out


def imports_of(module: str, path: Path) -> set[str]:
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.startswith("advdrive")}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.startswith("advdrive"):
                known = modules()
                found |= {f"{target}.{a.name}" if f"{target}.{a.name}" in known else target for a in node.names}
    return found


@pytest.mark.parametrize("module", sorted(modules()))
def test_no_import_runs_from_a_lower_layer_to_a_higher_one(module):
    mine = layer_of(module)
    upward = sorted(i for i in imports_of(module, modules()[module]) if layer_of(i) > mine)
    assert not upward, f"{module} ({LAYERS[mine][0]}) imports a higher layer: {upward}"
