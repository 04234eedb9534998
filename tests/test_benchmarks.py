"""The benchmarks are not run by the suite (they print figures, they assert nothing), so a
rename in the package can break one unnoticed: `bench_type_graph.py` imported a function
under the name it had before a rename, and nobody ran it for days. Each one
must at least import and offer its ``main``."""

import importlib.util
from pathlib import Path

import pytest

BENCHMARKS = sorted((Path(__file__).resolve().parents[1] / "benchmarks").glob("bench_*.py"))


def test_benchmarks_are_found():
    # An empty glob would leave the test below with no cases, passing silently.
    assert "bench_type_graph" in [path.stem for path in BENCHMARKS]


@pytest.mark.parametrize("path", BENCHMARKS, ids=lambda p: p.stem)
def test_benchmark_imports_and_has_main(path):
    spec = importlib.util.spec_from_file_location(f"benchmark_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)          # runs its imports, not its __main__ block
    assert callable(getattr(module, "main", None)), f"{path.name} has no main()"
