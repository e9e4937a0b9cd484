site_name: tinbuild
site_description: Exact Delaunay TINs and DEMs from scattered elevation points
repo_name: tinbuild
docs_dir: docs
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
  palette:
    - scheme: default
      primary: teal

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
  - mkdocs-click

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: sphinx
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            members_order: source
            merge_init_into_class: true
            show_signature_annotations: false
            separate_signature: true

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

not_in_nav: |
  /notes/*

nav:
  - Home: index.md
  - Guide:
      - Install and quick start: guide/install.md
      - Inputs and CRS: guide/inputs.md
      - Outputs: guide/outputs.md
      - DEMs: guide/dems.md
      - Trimming: guide/trimming.md
      - Breaklines: guide/breaklines.md
      - Simplified TINs: guide/simplify.md
      - Tiles and batches: guide/tiles.md
      - Dask: guide/dask.md
      - QGIS: guide/qgis.md
      - Python: guide/python.md
      - Performance: guide/performance.md
      - Robustness: guide/robustness.md
      - How it works: guide/how-it-works.md
  - Reference:
      - Command line: reference/cli.md
      - Python API: reference/api.md
  - Benchmarks:
      - Results: results.md
      - Notes: benchmarks.md
  - Design:
      - Architecture: architecture.md
      - Failures: failures.md
