# The API reference site: `mkdocs serve` serves it locally, `mkdocs build --strict` builds it into site/
# and fails on any warning (after `pip install -c constraints.txt -e ".[docs]"`; CONTRIBUTING.md).
site_name: assistrl
site_description: Assist curricula for deep reinforcement learning, with population based training.
docs_dir: docs
site_dir: site

# Every link of a page is checked, and each finding is a warning (so `--strict` fails on it): a missing
# page or file, a file left out of the site (exclude_docs), an absolute or unrecognised link, and a
# missing heading (the guides link headings by GitHub's anchors: see toc below).
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
# The figure folders' REPORT.md pages are reached from the Results page, not from the nav.
not_in_nav: |
  /results/**/REPORT.md
  /results/REPORT.md
  /results/superseded/README.md
# What .gitignore keeps out of the repository stays out of the site (checkpoints, TensorBoard files of
# a local run); every committed file under docs/ is on the site, so each link to one works there too.
exclude_docs: |
  *.pt
  tb/

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - toc.follow

nav:
  - Home: index.md
  - Guides:
      - Training: training.md
      - Assists: assist.md
      - Run folder: run_folder.md
      - Extending assistrl: extending.md
      - Architecture: architecture.md
      - Performance: performance.md
      - Adaptive schedule: adaptive.md
      - PPO defaults: ppo_defaults.md
      - Results: results/README.md
  - API reference:
      - api/index.md
      - assistrl: api/assistrl.md
      - assistrl.spec: api/spec.md
      - assistrl.algorithms: api/algorithms.md
      - assistrl.plugins: api/plugins.md
      - assistrl.schedules: api/schedules.md
      - assistrl.assist: api/assist.md
      - assistrl.run: api/run.md
      - assistrl.driver: api/driver.md
      - assistrl.executors: api/executors.md
      - assistrl.trainer: api/trainer.md
      - assistrl.analysis: api/analysis.md
      - assistrl.tune: api/tune.md
      - assistrl.sb3: api/sb3.md
      - assistrl.system: api/system.md
      - assistrl.validation: api/validation.md

markdown_extensions:
  - admonition
  - def_list
  - tables
  # the anchors GitHub gives headings ("(`--shards`)" -> "---shards"), so a link works on both
  - toc:
      permalink: true
      slugify: !!python/object/apply:pymdownx.slugs.slugify
        kwds:
          case: lower
  - pymdownx.highlight
  - pymdownx.superfences

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            # docs/griffe_rst.py: the docstrings' doctest blocks, simple tables, definition lists and
            # Sphinx roles (:class:`...`) as Markdown
            extensions:
              - docs/griffe_rst.py:RstMarkup:
                  # the modules of assistrl.analysis whose docstrings are Google-style
                  google:
                    - assistrl.analysis.adaptive_report
                    - assistrl.analysis.claims
                    - assistrl.analysis.groups
                    - assistrl.analysis.io
                    - assistrl.analysis.plots
                    - assistrl.analysis.readings
                    - assistrl.analysis.report
                    - assistrl.analysis.selection
                    - assistrl.analysis.stats
              - griffe_sphinx
            docstring_style: sphinx
            show_root_heading: true
            show_root_full_path: true
            heading_level: 1
            show_signature: true
            show_signature_annotations: true
            signature_crossrefs: true
            separate_signature: true
            members_order: source
            filters: ["!^_"]
            merge_init_into_class: true
            show_source: false
