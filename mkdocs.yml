site_name: perceptjax
site_description: >-
  JAX-native, differentiable closed perception-action loops: active perception, interactive
  perception and deep robot learning.
docs_dir: docs

# docs/generated/* are included into the chapter pages with pymdownx.snippets, not pages
# of their own; docs/generate.py writes them from docs/results/*.json (copied into the
# site as they are) and benchmarks/results/*.json.
exclude_docs: |
  generated/
  generate.py
  results/README.md
  __pycache__/

validation:
  anchors: warn

nav:
  - Home: index.md
  - Chapters:
      - "Ch. 2: self-calibration": chapters/ch2-selfcal.md
      - "Ch. 3: tracking": chapters/ch3-tracking.md
      - "Ch. 4: articulation": chapters/ch4-articulation.md
      - "Ch. 5: regrasping": chapters/ch5-regrasping.md
      - "Ch. 6: PILQR / MDGPS": chapters/ch6-pilqr.md
      - "Ch. 7: multi-modal imitation": chapters/ch7-imitation.md
      - "Ch. 8: skill embeddings": chapters/ch8-embedding.md
  - Tutorial: tutorial.md
  - Configs and sweeps: configs.md
  - Performance: performance.md
  - API reference:
      - core: api/core.md
      - observability: api/observability.md
      - trajectory: api/trajectory.md
      - estimation: api/estimation.md
      - systems: api/systems.md
      - planning: api/planning.md
      - control: api/control.md
      - envs: api/envs.md
      - learning: api/learning.md
      - io: api/io.md

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - toc.follow

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

# MathJax renders the arithmatex spans in the browser; the build itself fetches nothing.
extra_javascript:
  - https://cdn.jsdelivr.net/npm/mathjax@3/es5/tex-mml-chtml.js

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            # The docstrings give shapes ("[T, n]") instead of types, and document several
            # parameters on one line ("dyn, cexp, ref: as in ..."): neither is an error.
            docstring_options:
              warn_missing_types: false
              warn_unknown_params: false
            show_source: false
            members_order: source
            show_signature_annotations: true
            separate_signature: true
            heading_level: 2
            filters: ["!^_"]
            show_symbol_type_heading: true
            show_symbol_type_toc: true
