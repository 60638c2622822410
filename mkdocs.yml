# The documentation site: `mkdocs serve` (live preview) or `mkdocs build --strict`
# (what .ci/run does: a broken link, a missing page or a docstring that does not render
# fails). Needs the `docs` extra: pip install -e ".[docs]".
site_name: u6d-bench
site_description: Benchmark toolkit and leaderboard evaluator for unseen-object 6D pose estimation
docs_dir: docs
strict: true
theme:
  name: material
  font: false          # no Google Fonts: the site works offline
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
exclude_docs: |
  examples/*/build/
  examples/*/*.egg-info/
validation:
  nav:
    omitted_files: info      # pages not yet in the nav are listed, not fatal
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn
extra_css:
  - stylesheets/extra.css   # wrap wide code blocks; display formulas (docs/metrics.md)
markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            merge_init_into_class: true
            filters: ["!^_"]
            heading_level: 2
nav:
  - Home: index.md
  - Python quick start: quickstart.md
  - Evaluate a result file: evaluation.md
  - Annotate a mesh's symmetry:
      - The annotator and specs: symmetry.md
      - Shipped specs: symmetry-specs.md
  - Build a split: datasets.md
  - Make a synthetic benchmark: synthetic.md
  - Run a baseline: baselines.md
  - Host a leaderboard: leaderboard.md
  - Reference:
      - Metrics: metrics.md
      - Performance: performance.md
  - API reference:
      - Overview: api/index.md
      - u6d_bench (quick start): api/top.md
      - metrics: api/metrics.md
      - symmetry: api/symmetry.md
      - evaluation: api/evaluation.md
      - results: api/results.md
      - datasets: api/datasets.md
      - baselines.base: api/baselines.md
      - records and errors: api/records.md
  - Contributing: contributing.md
  - Changelog: changelog.md
