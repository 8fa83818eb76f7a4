site_name: camval
site_description: Validate camera models against real lens designs.
docs_dir: docs
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

nav:
  - Home: index.md
  - Conventions: conventions.md
  - Architecture: architecture.md
  - Stages:
      - Lens files and glass: lenses.md
      - Tracer and lens models: tracer.md
      - Rendering and exposure: rendering.md
      - Detection and calibration: calibration.md
      - Validation and reports: validation.md
      - lensfun and camera exports: lensfun.md
      - Scale-out: scale-out.md
      - Speed, accuracy and extremes: ladder.md
  - Tests: tests.md
  - CLI reference: cli.md
  - Python API: api.md

markdown_extensions:
  - attr_list
  - tables
  - toc:
      permalink: true
  - admonition
  - pymdownx.superfences
  - pymdownx.highlight

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  not_found: warn
  anchors: warn
