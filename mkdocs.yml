site_name: ftgn
site_description: Trajectory forecasting on temporal graphs — an Argoverse data pipeline and the FTGN model
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features: [navigation.sections, navigation.top, content.code.copy, search.highlight]
  palette: {primary: indigo}
hooks:
  - docs/hooks.py
markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc: {permalink: true}
  - pymdownx.highlight
  - pymdownx.superfences
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.typecheck]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            show_if_no_docstring: false
            members_order: source
            filters: ["!^_"]
            merge_init_into_class: true
validation:
  nav: {omitted_files: warn, not_found: warn}
  links: {not_found: warn, anchors: warn, absolute_links: ignore, unrecognized_links: warn}
nav:
  - Home: index.md
  - Tutorial: tutorial.md
  - Concepts: concepts.md
  - Training and runs: training.md
  - Evaluation report and explorer: report.md
  - Command-line reference: cli.md
  - Command-line conventions: conventions.md
  - Python API: python-api.md
  - API reference: api.md
  - Guarantees: guarantees.md
  - Scaling out: scaling.md
  - Argoverse 2: argoverse2.md
  - Architecture: architecture.md
  - Benchmarks: benchmarks.md
  - Model results: results.md
  - The FTGN method: FTGN_SPEC.md
  - Development: development.md
exclude_docs: |
  hooks.py
