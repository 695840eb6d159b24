site_name: nrmm
site_description: Energy and battery management for non-road hybrid machinery
repo_name: nrmm
docs_dir: docs
site_dir: site
strict: true

theme:
  name: material
  font: false          # no web fonts: the site builds and reads offline
  features:
    - navigation.sections
    - navigation.indexes
    - content.code.copy
  palette:
    - scheme: default
      primary: blue grey

extra_css:
  - stylesheets/extra.css

plugins:
  - search
  - offline
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            heading_level: 2
            members_order: source
            filters: ["!^_"]
            show_if_no_docstring: true
            merge_init_into_class: true
            show_signature_annotations: true
            separate_signature: true

markdown_extensions:
  - tables
  - admonition
  - attr_list
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.details
  - pymdownx.arithmatex:
      generic: true

validation:
  omitted_files: info
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

nav:
  - Home: index.md
  - Conventions: conventions.md
  - Topics:
      - Signals and data: signals.md
      - Virtual lab: lab.md
      - Cell models: cell-models.md
      - Design of experiments: doe.md
      - SoC estimation: soc-estimation.md
      - Powertrain and duty cycles: powertrain.md
      - Cascaded MPC: cascaded-mpc.md
      - Baselines (ECMS, DP): baselines.md
      - Cycle detection: cycle-detection.md
      - Studies at scale (Dask): studies.md
      - Faults in the loop: faults.md
      - Command line: cli.md
  - Results:
      - results/index.md
      - Reliability: results/reliability.md
  - API reference:
      - api/index.md
      - nrmm.signals: api/signals.md
      - nrmm.battery: api/battery.md
      - nrmm.powertrain: api/powertrain.md
      - nrmm.cycles: api/cycles.md
      - nrmm.lab: api/lab.md
      - nrmm.control: api/control.md
      - nrmm.simulation: api/simulation.md
      - nrmm.studies: api/studies.md
      - nrmm.reporting: api/reporting.md
  - Experiments: experiments.md
  - Contributing: contributing.md
