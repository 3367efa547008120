"""``--compile-profile``: per test, the wall time and JAX's compile time, in a real run."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent


def test_a_run_profiles_each_test_s_compilations(tmp_path):
    (tmp_path / "test_two.py").write_text(
        "import jax, numpy as np\n"
        "def test_compiles_twice():\n"
        "    jax.jit(lambda x: x + 1)(np.float32(1))\n"
        "    jax.jit(lambda x: x * 2)(np.ones(3, np.float32))\n"
        "def test_compiles_nothing():\n"
        "    assert 1 + 1 == 2\n"
    )
    out = tmp_path / "profile.json"
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")]),
    }
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "pytest",
            "-q",
            "-p",
            "compile_profile",
            "-p",
            "no:cacheprovider",
            "--compile-profile",
            str(out),
            "test_two.py",
        ],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stdout + run.stderr
    rows = json.loads(out.read_text())
    busy, idle = (
        rows["test_two.py::test_compiles_twice"],
        rows["test_two.py::test_compiles_nothing"],
    )
    assert busy["compilations"] == 2 and busy["compile_s"] > 0 and busy["trace_s"] > 0
    assert busy["wall_s"] >= busy["compile_s"] + busy["trace_s"]
    assert "compilations" not in idle and idle["wall_s"] < busy["wall_s"]
    assert "compile profile" in run.stdout and "2 tests" in run.stdout
