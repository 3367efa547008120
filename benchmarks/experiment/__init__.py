"""The paper's experiment (Section V): three methods × conditions × 30 seeds.

- :mod:`~benchmarks.experiment.seeds`: the 30 seeds, written down.
- :mod:`~benchmarks.experiment.conditions`: methods, conditions, and the resolved
  :class:`~benchmarks.experiment.conditions.EpisodeSpec` of each episode.
- :mod:`~benchmarks.experiment.runner`: a process pool or Ray, one JSONL line per
  episode, resumable.
- :mod:`~benchmarks.experiment.stats`: Wilson and bootstrap intervals.
- :mod:`~benchmarks.experiment.report`: the Markdown report (Tables II, III, Fig. 7, the
  recklessness sweep) and its plots.

The entry point is ``python benchmarks/paper_table.py`` (see its ``--help``). Nothing here
imports JAX at import time: spawned workers must set their XLA flags first.
"""
