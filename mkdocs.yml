# The documentation site: `pip install ".[docs]"`, then `mkdocs serve` (or `mkdocs build`
# and open site/index.html). CI builds it with `mkdocs build --strict`.
site_name: digloop
site_description: Closed-loop autonomous digging in simulation for backhoe excavators, force envelopes, the Rerun viewer
docs_dir: docs
site_dir: site

# every broken link, anchor or page left out of the nav fails `mkdocs build --strict`
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

theme:
  name: material
  features:
    - content.code.copy
    - navigation.sections
    - navigation.top
    - toc.follow

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Figures: figures.md
  - Reliability: reliability.md
  - Machines: machines.md
  - Calibration: calibration.md
  - Link IMUs: imus.md
  - Force envelope: envelope.md
  - Site: site.md
  - Gymnasium: gym.md
  - Simulator: simulator.md
  - Sources: sources.md
  - Architecture: architecture.md
  - API reference:
      - Overview: reference/index.md
      - kinematics: reference/kinematics.md
      - controller: reference/controller.md
      - envelope: reference/envelope.md
      - sim: reference/sim.md
      - runlog: reference/runlog.md
      - canbus: reference/canbus.md
      - viz: reference/viz.md
      - digloop: reference/digloop.md

extra_css:
  - stylesheets/extra.css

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
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: numpy
            heading_level: 2
            show_root_heading: true
            show_root_full_path: true
            show_source: false
            members_order: source
            merge_init_into_class: true
            show_if_no_docstring: false
            filters: ["!^_"]
