"""The jit benchmark suite: mpcbuilder's MPPI next to its peers, on the paper's OCP.

``python -m benchmarks`` runs every case and prints a table; ``--json PATH`` also writes
machine info and every measurement; ``--quick`` is the under-a-minute version (fewer K,
fewer repetitions, no torch.compile, no subprocess cases); ``--cases a,b`` picks cases.

What is measured, per case and implementation:

* compile time, split into trace + lower and XLA compile (``jax.jit(f).trace(...)``,
  ``.lower()``, ``.compile()`` on the very jit object the solver then calls, so the
  measured compile is the one the timed steps reuse); torch.compile's first call;
* step latency: median / min / max over repetitions (enough to pass a minimum count and
  a minimum time, capped by a maximum time), each step brought back to the host as
  ``u0`` only (``np.asarray(u0)`` waits for the whole computation);
* ratios: library median ÷ peer median for every peer measured at the same point in the
  same run (> 1: the library is slower). The library and the hand-fused JAX step are
  timed in alternation, call by call (:func:`time_interleaved`), so their ratio — the
  abstraction overhead — holds even on a machine whose speed drifts; the torch and NumPy
  peers are timed alone right after (their spinning OpenMP threads would slow XLA).

Cases: ``paper`` (K sweep, all peers), ``trig`` (the same with the opt-in polynomial
sin/cos, library and fused reference), ``iocp``, ``scaling_n`` and ``scaling_slots``
(with least-squares growth fits), ``feasibility``, ``shooting`` (if the optax solver
exists), ``recompile`` (every number changes each step; compilations counted),
``pcache`` (first-step latency of a fresh process with and without JAX's persistent
compilation cache, in subprocesses), and ``breakdown`` (where a step's time goes:
noise, sample costs, the library's extra nominal rollouts, Python dispatch).

The suite's modules, one concept each: :mod:`~benchmarks.suite.settings` (how hard it
measures), :mod:`~benchmarks.suite.timing` (the timer), :mod:`~benchmarks.suite.harness`
(a run's context, its rows and memoised points), the families of cases
(``cases_paper``, ``cases_scaling``, ``cases_api``, ``cases_batch``, ``cases_shooting``,
``cases_compile``, ``cases_breakdown``), :mod:`~benchmarks.suite.registry` (the list of
cases), :mod:`~benchmarks.suite.table` (the printed report) and
:mod:`~benchmarks.suite.cli` (the command line). :mod:`benchmarks.jit_suite` keeps the
old import path and ``python -m benchmarks.jit_suite``.
"""
