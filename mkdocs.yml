site_name: mpcbuilder
site_description: MPC primitives that form an algebra, in JAX
repo_url: https://github.com/mpcbuilder/mpcbuilder
docs_dir: docs
strict: true

theme:
  name: material
  features:
    - content.code.copy
    - navigation.sections

markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.arithmatex

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            extensions:
              - docs/hooks/griffe_examples.py:ExampleSections
            docstring_style: google
            docstring_options:
              # The house writes `a, b: ...` for two parameters that share a description.
              warn_unknown_params: false
              warn_missing_types: false
            show_source: false
            members_order: source
            show_root_heading: true
            show_submodules: false
            filters: ["!^_"]
            merge_init_into_class: true

exclude_docs: |
  hooks/

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Tutorials:
      - Write your own primitive: tutorials/primitive.md
      - Compose and solve an OCP: tutorials/ocp.md
      - Feasibility, the iOCP, the switcher: tutorials/switching.md
      - Batches and iterations: tutorials/batches.md
      - The highway loop: tutorials/highway.md
      - Planners: tutorials/planners.md
      - The benchmark suite: tutorials/benchmarks.md
  - The paper, mapped to the code: paper.md
  - Measurements:
      - Benchmarks: benchmarks.md
      - The paper's experiment: experiment.md
      - "The experiment's report (commit 6541000)": results/paper_table.md
      - "The report before turned bodies, the margin and IDLE (commit cf6f73a)": results/paper_table_cf6f73a.md
      - "The earlier report (780 episodes, commit 7ec211c)": results/paper_table_7ec211c.md
      - The safety claim at scale: at_scale.md
      - "The at-scale report (896 seeds)": results/scale_896.md
      - The local language model: local_llm.md
      - A warm second start: compile_cache.md
  - Design notes:
      - What made the step fast on XLA:CPU: design/xla-cpu.md
      - Why the iOCP assists less than in the paper: design/iocp.md
      - highway-env's traffic in JAX: design/traffic.md
      - One structure for every highway task: design/batched_builder.md
      - The closed loop in one program: design/closed_loop.md
      - Where the test suite's time goes: design/test_suite.md
  - API reference:
      - mpcbuilder: api/mpcbuilder.md
      - mpcbuilder.primitives: api/mpcbuilder.primitives.md
      - mpcbuilder.solvers: api/mpcbuilder.solvers.md
      - mpcbuilder.runtime: api/mpcbuilder.runtime.md
      - mpcbuilder.testing: api/mpcbuilder.testing.md
      - mpcbuilder.driving: api/mpcbuilder.driving.md
      - mpcbuilder.driving.envs: api/mpcbuilder.driving.envs.md
      - mpcbuilder.driving.traffic: api/mpcbuilder.driving.traffic.md
      - mpcbuilder.driving.batched: api/mpcbuilder.driving.batched.md
      - mpcbuilder.driving.closed_loop: api/mpcbuilder.driving.closed_loop.md
      - planner: api/planner.md
      - planner.hurried_jax: api/planner.hurried_jax.md
