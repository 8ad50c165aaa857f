site_name: droneoffline
site_description: A dataset-first offline RL toolkit for quadcopter control
docs_dir: docs
site_dir: site
strict: true
exclude_docs: |
  _scripts/
  _snippets/

theme:
  name: material
  features:
    - navigation.sections
    - navigation.indexes
    - content.code.copy

markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.arithmatex:
      generic: true

extra_css:
  - stylesheets/tables.css

extra_javascript:
  - assets/mathjax-config.js
  - https://unpkg.com/mathjax@3/es5/tex-mml-chtml.js

validation:
  nav:
    omitted_files: info
    not_found: warn
    absolute_links: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn

plugins:
  - search
  # the task pages, the dataset catalogue, the CLI and presets references and their GIFs:
  # generated at build time from the code, the recipes and the cards (docs/_scripts/)
  - gen-files:
      scripts:
        - docs/_scripts/gen_pages.py
  - literate-nav
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            members_order: source
            filters: ["!^_"]

nav:
  - Home: index.md
  - Quickstart: quickstart.md
  - Tasks: tasks/
  - Teachers: teachers.md
  - Datasets: datasets/
  - Getting data: getting-data.md
  - Dataset versioning: versioning.md
  - Protocol for papers: protocol.md
  - Dynamics-shift scenarios: scenarios.md
  - Algorithms:
      - algorithms/index.md
      - ADV-CQL, equation by equation: algorithms/adv-cql.md
      - Presets and settings: algorithms/presets.md
  - Results: results.md
  - Notes:
      - notes/index.md
      - Noisy medium data: notes/medium-data.md
      - The medium-replay check: notes/medium-replay-check.md
      - What the reference table shows: notes/reference-table.md
      - How long each learner needs: notes/budget.md
      - Which advice, the ablation: notes/advice-ablation.md
      - What the cards' baselines say: notes/cards.md
      - The SAC teachers: notes/sac-teachers.md
      - Design: notes/design.md
      - Speed: notes/speed.md
  - Reference:
      - CLI: reference/cli.md
      - Python API: reference/api.md
  - Licence and citation: citing.md
