"""The package's layers point one way and no package has an import cycle.

The contracts live in pyproject.toml ([tool.importlinter]); import-linter reads every import,
those inside functions included. The probe below checks that the linter sees a planted
upward import, so a green run means the contracts were checked, not skipped.
"""

import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def lint(root: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", "from importlinter.cli import lint_imports_command;"
                           " lint_imports_command()", "--no-cache"],
                          cwd=root, capture_output=True, text=True,
                          env={"PYTHONPATH": str(root), "PATH": "/usr/bin:/bin"})


def test_the_layer_contracts_hold():
    result = lint(ROOT)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-2000:]
    assert "0 broken" in result.stdout


def test_an_upward_import_inside_a_function_breaks_them(tmp_path):
    copy = tmp_path / "tree"
    shutil.copytree(ROOT / "stableplace", copy / "stableplace",
                    ignore=shutil.ignore_patterns("data", "__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", copy / "pyproject.toml")
    world = copy / "stableplace" / "sim" / "world.py"
    world.write_text(world.read_text() + "\n\ndef _probe():\n"
                     "    from stableplace.regrasp.planner import Planner\n    return Planner\n")
    result = lint(copy)
    assert result.returncode != 0
    assert "stableplace.sim is not allowed to import stableplace.regrasp" in result.stdout
