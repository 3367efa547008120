"""The persistent compilation cache: on by default in the demo and the experiment (issue 15,
item 4), its folder from the environment, and a folder that cannot be used is a warning.

No episode runs here: the demo's and the experiment's argument parsing and the cache set-up
are checked directly, and one pair of tiny subprocesses checks that a second process
really loads from the cache.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import jax
import pytest

from mpcbuilder.jit_cache import enable_persistent_cache

_KEYS = (
    "jax_compilation_cache_dir",
    "jax_persistent_cache_min_compile_time_secs",
    "jax_persistent_cache_min_entry_size_bytes",
)


@pytest.fixture(autouse=True)
def _restore_jax_config(monkeypatch):
    """Leave the process's JAX configuration (and the environment) as it was."""
    for var in ("MPCBUILDER_COMPILE_CACHE", "XDG_CACHE_HOME"):
        monkeypatch.delenv(var, raising=False)
    saved = {key: getattr(jax.config, key) for key in _KEYS}
    yield
    for key, value in saved.items():
        jax.config.update(key, value)


def test_the_env_var_names_the_folder(tmp_path, monkeypatch):
    monkeypatch.setenv("MPCBUILDER_COMPILE_CACHE", str(tmp_path / "mine"))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))  # the env var wins
    path = enable_persistent_cache()
    assert path == str(tmp_path / "mine") and os.path.isdir(path)
    assert jax.config.jax_compilation_cache_dir == path
    assert jax.config.jax_persistent_cache_min_compile_time_secs == 0.0


def test_xdg_cache_home_then_home(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert enable_persistent_cache() == str(tmp_path / "xdg" / "mpcbuilder" / "jax")
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert enable_persistent_cache() == str(tmp_path / "home" / ".cache" / "mpcbuilder" / "jax")


def test_an_explicit_path_wins(tmp_path, monkeypatch):
    monkeypatch.setenv("MPCBUILDER_COMPILE_CACHE", str(tmp_path / "env"))
    assert enable_persistent_cache(tmp_path / "given") == str(tmp_path / "given")


def test_a_folder_that_cannot_be_used_warns_and_leaves_the_cache_off(tmp_path, monkeypatch):
    before = jax.config.jax_compilation_cache_dir
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("MPCBUILDER_COMPILE_CACHE", str(blocker / "jax"))
    with pytest.warns(RuntimeWarning, match="persistent compilation cache off: cannot use"):
        assert enable_persistent_cache() is None
    assert jax.config.jax_compilation_cache_dir == before


@pytest.fixture(scope="module")
def demo(load_example):
    return load_example("highway_demo")


def test_the_demo_uses_the_cache_by_default(demo, tmp_path, monkeypatch):
    args = demo.parse_args([])
    assert (args.compile_cache, args.no_compile_cache) == (None, False)
    monkeypatch.setenv("MPCBUILDER_COMPILE_CACHE", str(tmp_path))
    assert demo.compile_cache(args) == str(tmp_path)
    assert jax.config.jax_compilation_cache_dir == str(tmp_path)
    # The old option still picks the folder.
    args = demo.parse_args(["--compile-cache", str(tmp_path / "other")])
    assert demo.compile_cache(args) == str(tmp_path / "other")


def test_no_compile_cache_turns_it_off(demo, tmp_path, monkeypatch):
    before = jax.config.jax_compilation_cache_dir
    monkeypatch.setenv("MPCBUILDER_COMPILE_CACHE", str(tmp_path / "unused"))
    args = demo.parse_args(["--no-compile-cache"])
    assert args.no_compile_cache and demo.compile_cache(args) is None
    assert jax.config.jax_compilation_cache_dir == before
    assert not (tmp_path / "unused").exists()
    with pytest.raises(SystemExit):  # one or the other
        demo.parse_args(["--no-compile-cache", "--compile-cache", str(tmp_path)])


def test_the_experiment_defaults_to_the_cache_too():
    pytest.importorskip("highway_env")
    from benchmarks.paper_table import parse_args

    args = parse_args([])
    assert (args.jax_cache, args.no_compile_cache) == (None, False)
    assert parse_args(["--jax-cache", "d"]).jax_cache == "d"  # the old name
    assert parse_args(["--compile-cache", "d"]).jax_cache == "d"
    assert parse_args(["--no-compile-cache"]).no_compile_cache


_CHILD = textwrap.dedent(
    """
    import logging, sys
    import jax, jax.numpy as jnp
    from mpcbuilder.jit_cache import enable_persistent_cache

    records = []
    handler = logging.Handler()
    handler.emit = lambda r: records.append(r.getMessage())
    logger = logging.getLogger("jax._src.compiler")
    logger.addHandler(handler)
    logger.setLevel(logging.DEBUG)
    print(enable_persistent_cache())
    jax.jit(lambda x: jnp.sin(x) * 3.0 + x)(jnp.arange(5.0)).block_until_ready()
    print(sum("Persistent compilation cache hit" in m for m in records))
    """
)


def test_a_second_process_loads_from_the_cache(tmp_path):
    env = {**os.environ, "MPCBUILDER_COMPILE_CACHE": str(tmp_path), "JAX_PLATFORMS": "cpu"}

    def run() -> list[str]:
        out = subprocess.run(
            [sys.executable, "-c", _CHILD], env=env, capture_output=True, text=True, check=True
        )
        return out.stdout.split()

    first = run()
    assert first == [str(tmp_path), "0"] and any(tmp_path.iterdir())
    second = run()
    assert second[0] == str(tmp_path) and int(second[1]) >= 1
