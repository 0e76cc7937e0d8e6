# The documentation site: mkdocs serve (live preview) or mkdocs build (into ./site/).
# tests/test_docs.py builds it with --strict: a broken link, anchor or API reference fails.
site_name: jaxcal
site_description: Kinematic calibration of parallel manipulators in JAX
docs_dir: docs
strict: true
exclude_docs: |
  examples/
  *.json
  _hooks.py
hooks:
  - docs/_hooks.py

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            # The docstrings are Markdown (equinox style: "**Arguments:**" lists), not a
            # Google/NumPy/Sphinx docstring style.
            docstring_style: null
            # One page per namespace: the members the module's __all__ lists, alphabetically.
            show_submodules: false
            filters: public
            members_order: alphabetical
            show_if_no_docstring: true
            show_root_heading: false
            show_root_toc_entry: false
            heading_level: 2
            show_source: false
            show_bases: true
            separate_signature: true
            show_signature_annotations: false
            show_symbol_type_heading: true
            show_symbol_type_toc: true

nav:
  - Home: index.md
  - Getting started: getting_started.md
  - The command line: cli.md
  - File formats: file_formats.md
  - Models:
      - The built-in models: models.md
      - Your own manipulator: your_own_manipulator.md
  - Measurements:
      - Instruments: measurements.md
      - Your own instrument: your_own_measurement.md
      - What exact data recover: instrument_recovery.md
  - Methods and rules: methods.md
  - Design studies:
      - Where to measure, what to build: design.md
      - Validation tables: design_validation.md
  - The reference study: reference_study.md
  - Measurement campaigns:
      - Frames, blunders, priors, tables: campaigns.md
      - A laser-tracker campaign, end to end: measurement_campaign.md
  - Speed: speed.md
  - API reference:
      - jaxcal: api/jaxcal.md
      - jaxcal.io: api/io.md
      - jaxcal.measurements: api/measurements.md
      - jaxcal.models: api/models.md
      - jaxcal.design: api/design.md
      - jaxcal.study: api/study.md
      - jaxcal.testing: api/testing.md
      - jaxcal.internal: api/internal.md
