# The documentation site: `make docs` builds it into site/ (mkdocs build --strict: every warning
# is an error); open site/index.html, or `.venv/bin/mkdocs serve` for a live preview.
# The guide is docs/*.md; docs/api/ holds the API reference, generated from the docstrings by
# mkdocstrings (Google style). tests/test_docs_site.py builds it and checks its internal links.
site_name: mobman-pin
site_description: Robust hybrid force/motion control of URDF mobile manipulators with DC-motor dynamics, backed by Pinocchio.
docs_dir: docs
site_dir: site
use_directory_urls: false  # plain .html files: the site opens from the disk without a server
strict: true
validation:  # every link is checked (and, under strict, an error when it is broken)
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
  not_found: warn
hooks:
  - tools/mkdocs_hooks.py  # the home page is README.md
exclude_docs: |
  data/
nav:
  - Home: index.md
  - Guide:
      - Using it: usage.md
      - Your own robot: new-robot.md
      - Scenario files: scenarios.md
      - Controllers: controllers.md
      - Acceptance bounds: acceptance.md
      - Robustness campaigns: campaigns.md
      - Realism (sensors, contact): realism.md
      - Stepping it yourself: stepping.md
      - Gymnasium environment: gym.md
      - Faults and errors: faults.md
      - Deviations from the paper: deviations.md
  - Design: design.md
  - Performance: performance.md
  - API reference:
      - Overview: api/index.md
      - The model and projections: api/model.md
      - The robot: api/robot.md
      - The plant and motors: api/plant.md
      - The controller interface: api/control.md
      - The laws: api/controllers.md
      - The simulation: api/sim.md
      - Run folders: api/results.md
      - Campaigns: api/campaigns.md
      - The Gymnasium environment: api/gym.md
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            docstring_options:
              warn_missing_types: false  # the types are in the signatures (mypy checks them)
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_symbol_type_heading: true
            members_order: source
            filters: ["!^_"]
            heading_level: 2
            merge_init_into_class: true
            show_if_no_docstring: false
            separate_signature: true
            show_signature_annotations: false
