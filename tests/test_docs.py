"""The documentation is tested: every ``>>>`` example of README.md and docs/*.md runs as a
doctest, docs/cli.md names every command and option of the command line, links between
the pages resolve inside the repository, and the project's text speaks of the project."""

import doctest
import os
import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
EXAMPLES = [page for page in PAGES if ">>> " in page.read_text()]
FLAGS = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE


def test_some_pages_have_examples():
    names = {page.name for page in EXAMPLES}
    assert {"README.md", "api.md"} <= names, names


@pytest.mark.parametrize("page", EXAMPLES, ids=lambda page: str(page.relative_to(ROOT)))
def test_examples_run(page, tmp_path, monkeypatch):
    """Each page's examples in order, in a fresh temporary folder (they write files)."""
    monkeypatch.chdir(tmp_path)
    result = doctest.testfile(str(page), module_relative=False, optionflags=FLAGS,
                              report=True, verbose=False)
    assert result.attempted > 0
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples failed"


def _commands():
    import typer

    from stableplace.cli import app

    def walk(command, path):
        if hasattr(command, "commands"):
            for name, sub in command.commands.items():
                yield from walk(sub, [*path, name])
        else:
            yield " ".join(path), command
    return list(walk(typer.main.get_command(app), []))


def test_cli_reference_names_every_command_and_option():
    text = (ROOT / "docs" / "cli.md").read_text()
    sections = re.split(r"^## ", text, flags=re.M)
    missing = []
    for name, command in _commands():
        section = next((s for s in sections if s.startswith(f"`stableplace {name}")), None)
        if section is None:
            missing.append(f"section for `stableplace {name}`")
            continue
        for param in command.params:
            if type(param).__name__.endswith("Argument") or getattr(param, "hidden", False):
                continue         # hidden: an old spelling kept for one release
            for flag in param.opts + param.secondary_opts:
                if flag != "--help" and f"`{flag}" not in section and f" {flag}`" not in section:
                    missing.append(f"{name}: {flag}")
    assert not missing, missing


LINK = re.compile(r"\]\(([^)\s]+)\)")


@pytest.mark.parametrize("page", PAGES, ids=lambda page: str(page.relative_to(ROOT)))
def test_links_stay_in_the_repository(page):
    """Relative links resolve to a file of the checkout; nothing points outside it."""
    bad = []
    for target in LINK.findall(page.read_text()):
        if re.match(r"[a-z]+:", target):       # http:, https:, file:, mailto: …
            bad.append(target)
            continue
        path = target.split("#")[0]
        if not path:                             # a section of the same page
            continue
        resolved = (page.parent / path).resolve()
        if ROOT not in resolved.parents or not resolved.exists():
            bad.append(target)
    assert not bad, bad


def test_no_lab_notebook_words():
    """The project speaks of the project: no file under version control mentions the work
    periods it was made in."""
    if not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    found = subprocess.run(["git", "grep", "-n", "-I", "-i", "-w", "-E", "sess" + "ions?"],
                           cwd=ROOT, capture_output=True, text=True,
                           env={**os.environ, "GIT_PAGER": "cat"})
    assert found.returncode == 1, found.stdout[:2000]
