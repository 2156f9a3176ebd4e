site_name: smm-studio
site_description: Draw where a robot's states should be; f-MAX state-marginal matching trains a policy to go there.
docs_dir: docs
site_dir: site
strict: true

theme:
  name: material
  font: false  # system fonts: the site reads offline and fetches nothing from elsewhere
  features:
    - navigation.sections
    - navigation.indexes  # a section's index.md is its own page (Results)
    - navigation.top
    - content.code.copy
    - search.highlight

extra_css:
  - stylesheets/extra.css

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Concepts: concepts.md
  - The studio: studio.md
  - Command line: cli.md
  - Python API: api.md
  - Environments: environments.md
  - Targets: targets.md
  - Sweeps and clusters: sweeps.md
  - Exporting a policy: export.md
  - Results:
      - results/index.md
      - Point-mass: results/point-mass.md
      - Pusher Draw: results/pusher-draw.md
      - Pusher Push: results/pusher-push.md
      - Fetch Push: results/fetch-push.md
      - User drawings: results/user-drawings.md
  - Performance: performance.md
  - Reliability: reliability.md
  - Development: development.md
  - History:
      - Point-mass: history/point-mass.md
      - Pusher Draw: history/pusher-draw.md
      - Pusher Push: history/pusher-push.md
      - Fetch Push: history/fetch-push.md

# Hooks render what must not drift from the code and the data: the CLI reference from the argparse parser, result
# tables from docs/results/*.json, the reward-shape figure from the divergence table.
hooks:
  - docs/hooks/cli_reference.py
  - docs/hooks/results_tables.py
  - docs/hooks/figures.py

# The hooks are build code, not pages (the result records beside the pages are copied: the tables link them).
exclude_docs: |
  hooks/

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.details

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            heading_level: 2
            members_order: source
            docstring_style: google
            # Docstrings name types in prose where the signature has none (FMax's **config); a missing name or a
            # broken reference still fails the strict build.
            docstring_options:
              warn_missing_types: false
            show_signature_annotations: true
            separate_signature: true
            merge_init_into_class: true
            filters: ["!^_"]
            show_labels: false  # not "class-attribute instance-attribute" on every TrainConfig field
