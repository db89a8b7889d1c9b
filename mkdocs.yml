site_name: emps-jax
site_description: A differentiable E-MPS particle solver in JAX for tsunami loads on bridges
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
nav:
  - Getting started: index.md
  - The method: method.md
  - User guide:
      - Cases and settings: cases.md
      - Configuration reference: configuration.md
      - The emps command: cli.md
      - The run file: run-file.md
      - Bridges and bearings: bridges.md
      - Surfaces, pictures and ParaView: surfaces.md
      - Design studies: design.md
      - One run on several devices: multi-device.md
  - Results:
      - Validation: validation.md
      - Loads: loads.md
      - Accuracy against cost: accuracy.md
      - Performance: performance.md
  - Developers:
      - How it is put together: architecture.md
      - API reference: api.md
      - Changelog: changelog.md
hooks:
  - docs/hooks.py
validation:
  links:
    not_found: warn
    absolute_links: warn
    unrecognized_links: warn
    anchors: warn
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
plugins:
  - search
  - autorefs
  - mkdocstrings:
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: sphinx
            show_source: false
            show_root_heading: true
            heading_level: 2
            members_order: source
            filters: ["!^_"]
