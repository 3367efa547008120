"""The documentation cannot rot: every ``python`` block runs, and the site builds strictly.

Each Markdown file (the README and every page under ``docs/``) is one test: its
```` ```python ```` blocks run in order in one namespace, as a reader would paste them. A
line ``# -> text`` in a block claims that the block prints ``text``; the claims of a block
must appear among its printed lines, in order. Blocks that only show shell commands are
```` ```bash ```` and are not run. ``mkdocs build --strict`` builds the site into a
temporary folder.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import subprocess
import sys
import types
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
FENCE = re.compile(r"^```python\n(.*?)^```\s*$", re.S | re.M)
CLAIM = re.compile(r"#\s*-> (.*?)\s*$", re.M)


def python_blocks(text: str) -> list[tuple[int, str]]:
    """The ``python`` blocks of a Markdown text, each with the line it starts on (0-based).

    Raises:
      AssertionError: a ```` ```python ```` fence is not a top-level block this reads
        (indented, or never closed), so it would silently not run.
    """
    blocks = [(text.count("\n", 0, m.start(1)), m.group(1)) for m in FENCE.finditer(text)]
    opened = len(re.findall(r"```python", text))
    assert opened == len(blocks), f"{opened} python fences, {len(blocks)} runnable blocks"
    return blocks


def run_blocks(text: str, filename: str) -> dict:
    """Run the blocks in order in one namespace and check their ``# -> `` claims.

    Tracebacks point at the Markdown file's own line numbers. The namespace is a module
    registered in ``sys.modules`` while the blocks run, as a script's ``__main__`` is
    (``dataclasses`` looks a class's module up there).
    """
    module = types.ModuleType("__docs__")
    namespace = module.__dict__
    sys.modules[module.__name__] = module
    try:
        for line, code in python_blocks(text):
            out = io.StringIO()
            with contextlib.redirect_stdout(out):
                # dont_inherit: the blocks do not get this file's __future__ imports
                exec(compile("\n" * line + code, filename, "exec", dont_inherit=True), namespace)
            _check_claims(code, out.getvalue(), f"{filename}:{line + 1}")
    finally:
        del sys.modules[module.__name__]
    return namespace


def _check_claims(code: str, output: str, where: str) -> None:
    printed = [p.strip() for p in output.splitlines()]
    rest = iter(printed)
    missing = [c for c in CLAIM.findall(code) if not any(p == c for p in rest)]
    assert not missing, (
        f"{where}: the block claims {missing[0]!r}, which it did not print (in order); "
        f"it printed {printed}"
    )


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_python_blocks_run(page: Path):
    run_blocks(page.read_text(), str(page.relative_to(ROOT)))


def test_a_broken_block_fails():
    ok = "```python\nx = 2\nprint(x + 1)  # -> 3\n```\n"
    assert run_blocks(ok, "ok.md")["x"] == 2
    with pytest.raises(ZeroDivisionError):
        run_blocks(ok + "text\n\n```python\nx / 0\n```\n", "raises.md")
    with pytest.raises(AssertionError, match="claims '4'"):
        run_blocks("```python\nprint(3)  # -> 4\n```\n", "wrong_claim.md")
    with pytest.raises(AssertionError, match="python fences"):
        run_blocks("- a list item\n\n  ```python\n  1 / 0\n  ```\n", "indented.md")


def test_readme_links_point_at_files():
    text = (ROOT / "README.md").read_text()
    targets = re.findall(r"\]\(([^)#:]+)(?:#[^)]*)?\)", text)
    assert targets
    missing = [t for t in targets if not (ROOT / t).exists()]
    assert not missing, f"README links to missing files: {missing}"


def test_site_builds_strictly(tmp_path: Path):
    site = tmp_path / "site"
    env = dict(os.environ, NO_MKDOCS_2_WARNING="1")
    run = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "-q", "-d", str(site)],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 0, run.stdout + run.stderr
    for page in ("index.html", "paper/index.html", "api/mpcbuilder/index.html"):
        assert (site / page).is_file(), page
    assert "check_feasibility" in (site / "api/mpcbuilder/index.html").read_text()
