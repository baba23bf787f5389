"""Imports run one way (README, "Where things live"): every ``handkit`` module imports only its own
floor and the floors below it, the task LightningModules and the capture chain never import each
other, and nothing in ``handkit`` imports ``data_tools``. Imports inside functions count as much as
those at the top."""

from __future__ import annotations

import ast
from pathlib import Path

import handkit

#: Bottom to top. Floor 0 is everything not named here (skeleton, hand, geometry, codecs, render,
#: models, losses, metrics, viz, plots, config, outputs, ...).
FLOORS: tuple[tuple[str, ...], ...] = (
    (),
    ("handkit.data",),
    ("handkit.export", "handkit.onnx_metadata", "handkit.checkpoints", "handkit.inference"),
    ("handkit.tasks", "handkit.capture"),
    ("handkit.teleop",),
    ("handkit.reports",),
    ("handkit.cli",),
)
#: Packages of one floor that stay apart (training and inference share only what lies below them).
APART = {"handkit.tasks", "handkit.capture"}
ROOT = Path(handkit.__file__).resolve().parent


def unit(module: str) -> tuple[int, str]:
    """(floor, the package or module of that floor the module belongs to); ``data_tools`` is above all."""
    if module.split(".")[0] == "data_tools":
        return len(FLOORS), "data_tools"
    for level, names in enumerate(FLOORS):
        for name in names:
            if module == name or module.startswith(name + "."):
                return level, name
    return 0, "handkit"


def imports_of(path: Path) -> list[tuple[int, str]]:
    """(line, module) of every absolute import of a handkit or data_tools module in the file."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        names = ([node.module] if isinstance(node, ast.ImportFrom) and node.module and node.level == 0
                 else [a.name for a in node.names] if isinstance(node, ast.Import) else [])
        found += [(node.lineno, n) for n in names if n.split(".")[0] in ("handkit", "data_tools")]
    return found


def test_every_import_runs_downwards():
    wrong = []
    for path in sorted(ROOT.rglob("*.py")):
        module = ".".join(("handkit", *path.relative_to(ROOT).with_suffix("").parts)).removesuffix(".__init__")
        here, own = unit(module)
        for line, target in imports_of(path):
            there, theirs = unit(target)
            if there > here or (theirs != own and {own, theirs} <= APART):
                wrong.append(f"{path.relative_to(ROOT.parent)}:{line}: {module} imports {target}")
    assert not wrong, "imports against the README's direction:\n" + "\n".join(wrong)


def test_the_rule_catches_a_wrong_way_import(tmp_path):
    """The check itself: a capture module importing a task, a report importing the CLI."""
    (tmp_path / "m.py").write_text("from handkit.tasks.pose3d import Pose3DTask\n\ndef f():\n    import handkit.cli.train\n")
    found = imports_of(tmp_path / "m.py")
    assert found == [(1, "handkit.tasks.pose3d"), (4, "handkit.cli.train")]
    assert unit("handkit.capture.evaluate") == (3, "handkit.capture") and unit("handkit.tasks.pose3d")[0] == 3
    assert unit("handkit.metrics.pose3d") == (0, "handkit") and unit("data_tools.cli")[0] == len(FLOORS)
