"""mpcbuilder's benchmarks: ``python -m benchmarks [--quick] [--json PATH]``.

:mod:`benchmarks.suite` is the suite (``benchmarks.jit_suite`` its old entry point),
:mod:`benchmarks.problem` the paper's OCP it measures, :mod:`benchmarks.peers` the
hand-written and third-party MPPIs it races, and :mod:`benchmarks.machine` what it records
about the machine.
"""
