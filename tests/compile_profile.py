"""Where the suite's time goes: ``python -m pytest --compile-profile PATH`` (opt-in).

Per test, the wall time of its run (setup, call, teardown) and what JAX's monitoring events
say this process spent in that time: tracing to a jaxpr, lowering to StableHLO, XLA's
backend compile (and how many compilations), and the compile time the persistent cache
saved. Written as JSON to ``PATH`` and summed in the terminal summary (the twenty slowest
tests). Work done in subprocesses (the experiment's pool workers, Ray actors, the local
model's server) shows as wall time only. Imported by tests/conftest.py; nothing here runs
unless the option is given.
"""

from __future__ import annotations

import collections
import json
import time
from pathlib import Path

import pytest

#: JAX's duration events, by the short name the profile gives them.
EVENTS = {
    "trace_s": "/jax/core/compile/jaxpr_trace_duration",
    "lower_s": "/jax/core/compile/jaxpr_to_mlir_module_duration",
    "compile_s": "/jax/core/compile/backend_compile_duration",
    "cache_saved_s": "/jax/compilation_cache/compile_time_saved_sec",
}
_NAMES = {event: name for name, event in EVENTS.items()}


def pytest_addoption(parser):
    parser.addoption(
        "--compile-profile",
        metavar="PATH",
        default=None,
        help="write per test its wall time and JAX's trace, lowering and compile time "
        "(JSON), and sum them in the terminal summary",
    )


class _Profile:
    def __init__(self, path: Path):
        self.path = path
        self.current: str | None = None
        self.rows: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)

    def listen(self, event: str, duration: float, **_: object) -> None:
        name = _NAMES.get(event)
        if name is not None and self.current is not None:
            self.rows[self.current][name] += duration
            if name == "compile_s":
                self.rows[self.current]["compilations"] += 1


_profile: _Profile | None = None


def pytest_configure(config):
    global _profile
    path = config.getoption("--compile-profile", default=None)
    if path is None:
        return
    import jax.monitoring

    _profile = _Profile(Path(path))
    jax.monitoring.register_event_duration_secs_listener(_profile.listen)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    if _profile is None:
        yield
        return
    _profile.current = item.nodeid
    start = time.perf_counter()
    yield
    _profile.rows[item.nodeid]["wall_s"] += time.perf_counter() - start
    _profile.current = None


def pytest_terminal_summary(terminalreporter):
    if _profile is None or not _profile.rows:
        return
    rows = {k: dict(v) for k, v in _profile.rows.items()}
    _profile.path.write_text(json.dumps(rows, indent=1, sort_keys=True))
    fields = ("wall_s", *EVENTS)
    total = {f: sum(r.get(f, 0.0) for r in rows.values()) for f in fields}
    n = sum(r.get("compilations", 0) for r in rows.values())
    write = terminalreporter.write_line
    terminalreporter.section("compile profile")
    write(
        f"{len(rows)} tests, {total['wall_s']:.0f} s: XLA compile {total['compile_s']:.0f} s "
        f"({n} compilations), tracing {total['trace_s']:.0f} s, lowering "
        f"{total['lower_s']:.0f} s, saved by the persistent cache {total['cache_saved_s']:.0f} s"
        f" (written to {_profile.path})"
    )
    write(f"{'wall':>7} {'compile':>8} {'n':>5} {'trace':>6} {'lower':>6}  test")
    for nodeid, r in sorted(rows.items(), key=lambda kv: -kv[1].get("wall_s", 0.0))[:20]:
        write(
            f"{r.get('wall_s', 0):7.1f} {r.get('compile_s', 0):8.1f} "
            f"{r.get('compilations', 0):5d} {r.get('trace_s', 0):6.1f} "
            f"{r.get('lower_s', 0):6.1f}  {nodeid}"
        )
