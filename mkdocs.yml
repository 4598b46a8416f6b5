site_name: jaxdmp
site_description: Dynamic Movement Primitives in JAX, trained with CMA-ES on MuJoCo robots
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
nav:
  - Home: index.md
  - Formulations: formulations.md
  - Guide: guide.md
  - Train a gait for your robot: robots.md
  - Experiments:
      - experiments.md
      - Toy fit: experiments/toy-fit.md
      - Toy RL: experiments/toy-rl.md
      - Five-link walker: experiments/walker.md
      - Cat-sized quadruped: experiments/quadruped.md
      - Via-point task: experiments/viapoint.md
      - Optimizers compared: experiments/optimizers.md
      - Robustness: experiments/robustness.md
  - Benchmarks: benchmarks.md
  - Faults: faults.md
  - Contributing: contributing.md
  - API reference: api.md
markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            heading_level: 3
            members_order: source
            filters: ["!^_"]
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
