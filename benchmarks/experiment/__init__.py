"""The paper's experiment (Section V): three methods × conditions × 30 seeds.

What runs:

- :mod:`~benchmarks.experiment.seeds`: the 30 seeds, written down.
- :mod:`~benchmarks.experiment.conditions`: methods, conditions, and the resolved
  :class:`~benchmarks.experiment.conditions.EpisodeSpec` of each episode
  (:mod:`~benchmarks.experiment.condition`: what a condition is).

How it runs (:mod:`~benchmarks.experiment.runner` is the entry point):

- :mod:`~benchmarks.experiment.settings`: what every worker is told, timeout included.
- :mod:`~benchmarks.experiment.worker`: inside a worker, one episode's setup and run.
- :mod:`~benchmarks.experiment.pool` and :mod:`~benchmarks.experiment.ray_driver`: the
  two drivers, which replace a worker that dies or hangs.
- :mod:`~benchmarks.experiment.attempts`: retry once, then a failure record.
- :mod:`~benchmarks.experiment.records`: the JSONL, one line per episode, resumable.
- :mod:`~benchmarks.experiment.faults`: episodes that die or hang on purpose (tests only).

What it reports (:mod:`~benchmarks.experiment.report` is the entry point):

- :mod:`~benchmarks.experiment.aggregate` and :mod:`~benchmarks.experiment.stats`: totals,
  Wilson and bootstrap intervals.
- :mod:`~benchmarks.experiment.paper_tables` (with the paper's values,
  :mod:`~benchmarks.experiment.paper_values`), :mod:`~benchmarks.experiment.sections`,
  :mod:`~benchmarks.experiment.planner_report`: the Markdown sections;
  :mod:`~benchmarks.experiment.markdown`: their cells; :mod:`~benchmarks.experiment.plots`.

The entry point is ``python benchmarks/paper_table.py`` (see its ``--help``). Nothing here
imports JAX at import time: spawned workers must set their XLA flags first.
"""
