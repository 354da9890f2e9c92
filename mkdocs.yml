# The documentation site: `mkdocs build --strict` (run by .ci/run), `mkdocs serve` to read it.
# Install: pip install -e ".[docs]" -c constraints.txt
site_name: maisac
site_description: Movable-antenna ISAC in low-altitude multi-UAV networks (HDBSCAN + SAC)
docs_dir: docs
site_dir: build/site  # build/ is ignored by git
strict: true
exclude_docs: |
  *.py
  figures/*.csv
  figures/*.json
# README.md (the guide, the home page), benchmarks/README.md and the API pages: docs/hooks.py
hooks:
  - docs/hooks.py
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
nav:
  - Guide: index.md
  - The model: model.md
  - Training: training.md
  - Reproducing the paper: reproducing.md
  - Results: results.md
  - Reliability: reliability.md
  - Benchmarks:
      - Speed and figures: benchmarks.md
      - Probes: probes.md
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
markdown_extensions:
  - tables
  - toc:
      permalink: true
  - admonition
  - pymdownx.highlight
  - pymdownx.superfences
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: null
            extensions:
              - docs/griffe_blocks.py:InputsReturnsBlocks
            show_source: true
            show_root_heading: false
            show_root_toc_entry: false
            members_order: source
            heading_level: 2
            show_signature_annotations: true
            separate_signature: true
            merge_init_into_class: true
            filters: ["!^_"]
