# The documentation site: `pip install -e ".[docs]" && mkdocs build --strict` (tests/test_site.py
# builds it so; warnings are errors, a broken link or anchor fails). A new page is one line in nav.
site_name: mwip-fmi
site_description: The MWIP of Huang et al. (2010) as FMI 2.0/3.0 co-simulation FMUs and SSP systems
docs_dir: docs
site_dir: build/site
strict: true
theme:
  name: mkdocs
  highlightjs: false  # highlighting by Pygments at build time, its style sheet served with the site
extra_css:
  - css/pygments.css  # written by docs/hooks.py
exclude_docs: |
  *.py
  __pycache__/
hooks:
  - docs/hooks.py
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
not_in_nav: |
  /results/
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            heading_level: 3
            separate_signature: true
            show_signature_annotations: true
            members_order: source
markdown_extensions:
  - toc:
      permalink: true
  - tables
  - pymdownx.highlight:
      use_pygments: true
  - pymdownx.superfences
  # lists nested by 2 spaces, as the pages (and GitHub) write them; Python-Markdown alone wants 4
  # and flattens the rest into the parent list
  - mdx_truly_sane_lists:
      nested_indent: 2
      truly_sane: false
nav:
  - Home: index.md
  - Getting started:
      - User guide: user-guide.md
      - Import guide: IMPORT_GUIDE.md
      - Command-line options: cli.md
  - Guides:
      - Studies: studies.md
      - The FMUs: fmus.md
      - Standalone FMUs: standalone.md
      - Linearizing: linearize.md
      - SSP systems: ssp.md
      - Other people's FMUs: third-party.md
      - Your own controller: swap.md
      - Compatibility information: compat.md
      - Outside Python: outside-python.md
      - Modelica: modelica.md
  - Reference:
      - FMU variables: variables.md
      - API reference: api.md
      - Checks and numbers: checks.md
      - Benchmarks: benchmarks.md
      - Known issues: known-issues.md
      - Changelog: changelog.md
  - Background:
      - The model: MODEL.md
      - Reproduction: reproduction.md
      - The report: report/REPORT.md
      - How it works: how-it-works.md
      - Hardening: HARDENING.md
      - Architecture: ARCHITECTURE.md
