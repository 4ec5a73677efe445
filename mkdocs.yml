# The documentation site: pip install -e ".[docs]" && mkdocs build --strict (or mkdocs serve)
site_name: quad-formation
site_description: >-
  Multi-quadrotor leader-follower formation flight: a PettingZoo environment with the nominal
  model exposed for MPC, and RNN-DE-MPC, MPC, PID and RL baselines behind one policy interface.
docs_dir: docs
site_dir: site
strict: true
use_directory_urls: true
exclude_docs: |
  hooks.py
hooks:
  - docs/hooks.py

theme:
  name: material
  font: false  # no web fonts fetched from outside: the site works offline
  features:
    - navigation.sections
    - navigation.top
    - navigation.indexes
    - search.highlight
    - content.code.copy
  palette:
    - scheme: default
      primary: indigo

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - footnotes
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.superfences
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

extra_javascript:
  - javascripts/mathjax.js
  - https://cdn.jsdelivr.net/npm/mathjax@3/es5/tex-mml-chtml.js

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: google
            docstring_options:
              ignore_init_summary: true
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            heading_level: 2
            members_order: source
            filters: ["!^_"]
            merge_init_into_class: true
            separate_signature: true
            show_signature_annotations: true
            show_if_no_docstring: false

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Environment:
      - Specification: environment/index.md
      - Physics and disturbances: environment/physics.md
      - Scenarios:
          - environment/scenarios/index.md
          - paper: environment/scenarios/paper.md
          - paper_nominal: environment/scenarios/paper_nominal.md
          - tracking: environment/scenarios/tracking.md
          - figure_eight: environment/scenarios/figure_eight.md
          - waypoints: environment/scenarios/waypoints.md
          - line: environment/scenarios/line.md
          - v: environment/scenarios/v.md
          - grid: environment/scenarios/grid.md
  - Controllers: controllers.md
  - Evaluate and compare: evaluate.md
  - Tuning protocol: tuning.md
  - Train RL: train-rl.md
  - Scale out: scale-out.md
  - Results: results.md
  - Design notes: design.md
  - Developing: DEVELOPING.md
  - Changelog: changelog.md
  - API reference:
      - api/index.md
      - Environment: api/env.md
      - Configuration: api/config.md
      - Policies and presets: api/presets.md
      - PID: api/pid.md
      - MPC: api/mpc.md
      - RNN: api/rnn.md
      - RL: api/rl.md
      - Evaluation: api/evaluation.md
      - Studies: api/compare.md
      - Executors: api/executors.md
