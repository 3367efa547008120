"""mpcbuilder.runtime: CPU lists, and pinning that refuses to come too late."""

import subprocess
import sys

import jax.numpy as jnp
import pytest

from mpcbuilder.runtime import available_cpus, parse_cpus, use_cpus


@pytest.mark.parametrize(
    ("spec", "cores"),
    [("all", None), ("0", (0,)), (" 2,0 ", (0, 2)), ("0-3", (0, 1, 2, 3)), ("1,0-1", (0, 1)),
     (3, (3,)), ([1, 0], (0, 1))],
)  # fmt: skip
def test_parse_cpus(spec, cores):
    assert parse_cpus(spec) == cores


def test_first_is_the_first_available_core():
    assert parse_cpus("first") == available_cpus()[:1]


@pytest.mark.parametrize("spec", ["", "x", "3-1", "-1", ",", "0-"])
def test_parse_cpus_rejects_malformed_lists(spec):
    with pytest.raises(ValueError):
        parse_cpus(spec)


def test_unavailable_core_is_refused():
    with pytest.raises(ValueError, match="not available"):
        use_cpus(max(available_cpus()) + 1)


def test_pinning_after_jax_started_is_refused():
    jnp.zeros(1).block_until_ready()  # this process's backend is up
    with pytest.raises(RuntimeError, match="before the first JAX computation"):
        use_cpus(available_cpus()[0])
    assert use_cpus("all") == available_cpus()  # "all" changes nothing, so it is allowed


def test_importing_the_packages_leaves_jax_unstarted_so_pinning_works():
    # In a fresh process: import everything a script would, pin, then compute.
    core = available_cpus()[-1]
    code = (
        "import mpcbuilder, mpcbuilder.envs, mpcbuilder.solvers, planner, os\n"
        f"print(mpcbuilder.use_cpus({core}))\n"
        "import jax.numpy as jnp; jnp.ones(3).sum().block_until_ready()\n"
        "print(sorted(os.sched_getaffinity(0)))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120
    ).stdout.split("\n")
    assert out[0] == f"({core},)" and out[1] == f"[{core}]"
