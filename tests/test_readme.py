"""The README's code runs and prints what the README says it prints."""

import contextlib
import io
import re
from pathlib import Path

README = Path(__file__).resolve().parent.parent / "README.md"


def test_readme_example_runs_and_prints_what_it_claims():
    text = README.read_text()
    block = re.search(r"```python\n(.*?)```", text, re.S).group(1)
    claims = re.findall(r"# -> (.*)", block)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(block, "README.md", "exec"), {})
    printed = out.getvalue().strip().splitlines()
    assert claims and printed[: len(claims)] == claims


def test_readme_starts_with_the_two_commands():
    text = README.read_text()
    first_block = re.search(r"```bash\n(.*?)```", text, re.S).group(1).splitlines()
    assert first_block[0].startswith(
        'pip install -e ".[highway,llm]" && python examples/highway_demo.py'
    )
    assert first_block[1].startswith('pip install -e ".[dev]" && python -m pytest')
    ci = (README.parent / ".ci" / "run").read_text()
    assert 'pip install -e ".[dev]"' in ci and "python -m pytest" in ci
