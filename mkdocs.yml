site_name: coopfg
site_description: Cooperative localization with only inter-vehicle ranging
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - The command line: commands.md
  - What bad input gets: bad-input.md
  - The consistency verdict: verdicts.md
  - Estimators: estimators.md
  - Teams: teams.md
  - Recordings: recordings.md
  - Your own estimator: your-estimator.md
  - Reproducibility: reproducibility.md
  - Layout: layout.md
  - API: api.md
markdown_extensions:
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          options:
            docstring_style: sphinx
            show_source: false
            show_root_heading: true
            heading_level: 3
