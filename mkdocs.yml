site_name: grc
site_description: Experiment runner for robot path execution in deformable environments with the Gradient Rejection Controller
repo_url: https://github.com/grc-runner/grc
strict: true
theme:
  name: material
  features: [navigation.sections, content.code.copy]
nav:
  - Guide: index.md
  - Scenarios: scenarios.md
  - Scenario reference: reference/scenario.md
  - Log contract: logs.md
  - Python API:
      - Reading logs (example): api/example.md
      - grc.logs: api/logs.md
      - grc.core: api/core.md
      - Backends: api/backends.md
exclude_docs: |
  hooks.py
hooks:
  - docs/hooks.py
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            heading_level: 2
            members_order: source
            filters: ["!^_"]
markdown_extensions:
  - admonition
  - tables
  - toc: {permalink: true}
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
