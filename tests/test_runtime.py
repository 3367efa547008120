"""mpcbuilder.runtime: CPU lists, and pinning that refuses to come too late."""

import os
import subprocess
import sys

import jax.numpy as jnp
import pytest

from mpcbuilder import runtime
from mpcbuilder.runtime import available_cpus, parse_cpus, use_cpus, use_small_loop_kernels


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
        "import mpcbuilder, mpcbuilder.runtime, mpcbuilder.driving.envs, planner, os\n"
        f"print(mpcbuilder.runtime.use_cpus({core}))\n"
        "import jax.numpy as jnp; jnp.ones(3).sum().block_until_ready()\n"
        "print(sorted(os.sched_getaffinity(0)))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120
    ).stdout.split("\n")
    assert out[0] == f"({core},)" and out[1] == f"[{core}]"


def test_small_loop_kernels_merge_into_xla_flags(monkeypatch):
    monkeypatch.setattr(runtime, "_backend_started", lambda: False)
    monkeypatch.setenv(
        "XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false --xla_backend_extra_options=a=1"
    )
    flags = use_small_loop_kernels(4096).split()
    assert flags == [
        "--xla_cpu_multi_thread_eigen=false",
        f"--xla_backend_extra_options=a=1,{runtime.SMALL_LOOP_OPTION}=4096",
    ]
    assert use_small_loop_kernels(4096).split() == flags  # the same value again: a no-op
    with pytest.raises(ValueError, match="already sets"):
        use_small_loop_kernels(0)
    with pytest.raises(ValueError, match="non-negative"):
        use_small_loop_kernels(-1)


def test_small_loop_kernels_after_jax_started_are_refused(monkeypatch):
    monkeypatch.delenv("XLA_FLAGS", raising=False)
    jnp.zeros(1).block_until_ready()
    with pytest.raises(RuntimeError, match="before the first JAX computation"):
        use_small_loop_kernels()


@pytest.mark.parametrize(("max_bytes", "hoisted"), [(runtime.SMALL_LOOP_BYTES, True), (0, False)])
def test_small_loop_kernels_reach_xla(max_bytes, hoisted):
    # In a fresh process: XLA reads the flag when its backend starts. An unbatched
    # 20-step rollout is hoisted into one kernel (XLA tags it xla_cpu_small_call) or not.
    code = (
        "import mpcbuilder.runtime, jax, jax.numpy as jnp\n"
        f"mpcbuilder.runtime.use_small_loop_kernels({max_bytes})\n"
        "def body(c, u):\n"
        "    x, v = c\n"
        "    return (x + v * jnp.cos(u) * 0.05, v + u * 0.05), x\n"
        "f = jax.jit(lambda us: jax.lax.scan(body, (0.0, 25.0), us))\n"
        "print('xla_cpu_small_call' in f.lower(jnp.zeros(20)).compile().as_text())\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        check=True,
        timeout=120,
        env=env,
    ).stdout.split()
    assert out == [str(hoisted)]


@pytest.mark.parametrize(("cores", "expected"), [((0,), runtime.ALL_LOOPS), ((0, 1), 65536)])
def test_small_loop_default_is_every_loop_on_one_core_else_64_kib(monkeypatch, cores, expected):
    monkeypatch.setattr(runtime, "_backend_started", lambda: False)
    monkeypatch.setattr(runtime, "available_cpus", lambda: cores)
    monkeypatch.delenv("XLA_FLAGS", raising=False)
    flags = use_small_loop_kernels()
    assert flags == f"--xla_backend_extra_options={runtime.SMALL_LOOP_OPTION}={expected}"


@pytest.mark.parametrize(
    ("spec", "value"), [("auto", None), (None, None), ("off", 0), (" 4096 ", 4096), (0, 0)]
)
def test_parse_loop_bytes(spec, value):
    assert runtime.parse_loop_bytes(spec) == value


@pytest.mark.parametrize("spec", ["", "64k", "-1", "keep"])
def test_parse_loop_bytes_rejects_the_rest(spec):
    with pytest.raises(ValueError):
        runtime.parse_loop_bytes(spec)
