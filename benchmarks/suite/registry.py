"""The list of cases: every case module's functions under their names, in the run's order.

The one place that imports every family of cases; the harness and the cases never
import it (so a new case is added here, and nowhere else knows the full list).
"""

from __future__ import annotations

from collections.abc import Callable

from benchmarks.suite.cases_api import case_builder, case_feasibility, case_iterations
from benchmarks.suite.cases_batch import case_batch
from benchmarks.suite.cases_breakdown import case_breakdown
from benchmarks.suite.cases_compile import case_pcache, case_recompile
from benchmarks.suite.cases_paper import case_iocp, case_lean, case_paper, case_trig, case_turned
from benchmarks.suite.cases_scaling import case_scaling_n, case_scaling_slots
from benchmarks.suite.cases_shooting import case_shooting
from benchmarks.suite.harness import Context

CASES = (
    "paper",
    "trig",
    "lean",
    "iocp",
    "turned",
    "scaling_n",
    "scaling_slots",
    "feasibility",
    "iterations",
    "batch",
    "builder",
    "shooting",
    "recompile",
    "pcache",
    "breakdown",
)
#: Cases left out of --quick unless asked for by name (subprocesses and cold caches).
SLOW_CASES = ("pcache",)

CASE_FUNCS: dict[str, Callable[[Context], None]] = {
    "paper": case_paper,
    "trig": case_trig,
    "lean": case_lean,
    "iocp": case_iocp,
    "turned": case_turned,
    "scaling_n": case_scaling_n,
    "scaling_slots": case_scaling_slots,
    "feasibility": case_feasibility,
    "iterations": case_iterations,
    "batch": case_batch,
    "builder": case_builder,
    "shooting": case_shooting,
    "recompile": case_recompile,
    "pcache": case_pcache,
    "breakdown": case_breakdown,
}
