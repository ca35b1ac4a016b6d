# Jupyter Book 1.x configuration: https://jupyterbook.org/en/stable/customize/config.html
title: "Feature-Based Mapping for Mobile Robots"
author: "The lmlib course authors"
copyright: "2026"
logo: ""
only_build_toc_files: true
exclude_patterns: [_build, .venv, venv, "**/.ipynb_checkpoints", .git, .ci, "**/node_modules", .pytest_cache, "**/.pytest_cache", artifacts, "**/__pycache__", .ruff_cache, .hypothesis, "*.egg-info", .github, benchmarks, grades, submissions]

execute:
  # Every chapter is executed at build time, so the book can never go stale;
  # jupyter-cache keeps unchanged notebooks from running twice.
  execute_notebooks: cache
  timeout: 300
  allow_errors: false
  exclude_patterns: ["exercises/*"]

bibtex_bibfiles:
  - references.bib

repository:
  url: https://github.com/lmlib-course/landmark-mapping
  path_to_book: ""
  branch: main

html:
  use_repository_button: true
  use_issues_button: false
  use_edit_page_button: false
  use_multitoc_numbering: true
  home_page_in_navbar: true

# Every notebook page (chapters and exercises alike) gets these in its top bar.
launch_buttons:
  # JupyterLab, on Binder and on a JupyterHub: the same `lab/tree/...` path as the
  # lecturer's guide's nbgitpuller links (`python -m lmgrade links --hub URL`).
  notebook_interface: jupyterlab
  binderhub_url: https://mybinder.org
  colab_url: https://colab.research.google.com
  # A course's JupyterHub (with nbgitpuller installed), e.g. https://hub.example.edu: set it
  # and every notebook page gets a JupyterHub button too. Empty: no such button.
  jupyterhub_url: ""

parse:
  myst_enable_extensions: [amsmath, dollarmath, colon_fence, deflist, substitution, linkify]

sphinx:
  # Merge `config` below into the options Jupyter Book derives (html_theme_options above).
  recursive_update: true
  # book/_ext/offline_html.py: drops sphinx-thebe's unused scripts (a CDN URL and a console error).
  local_extensions:
    offline_html: book/_ext/
    bibstyle: book/_ext/
  extra_extensions:
    - sphinx_exercise
    - sphinx_proof
    - sphinx-mathjax-offline
    - sphinx.ext.graphviz
  config:
    nb_execution_raise_on_error: true
    graphviz_output_format: svg
    nb_merge_streams: true
    # Markdown that a cell prints (result tables) is GitHub-flavoured: CommonMark has no tables,
    # and a table printed as `| a | b |` would show as raw pipe text.
    nb_render_markdown_format: gfm
    bibtex_reference_style: authoryear   # author_year with '; ' between works (book/_ext/bibstyle.py)
    suppress_warnings: ["mystnb.unknown_mime_type"]
    html_show_copyright: true
    # pydata-sphinx-theme logs a console error ("invalid theme mode") on a fresh
    # browser profile unless a default colour mode is set; light keeps figures legible.
    html_context:
      default_mode: light
    html_theme_options:
      # pydata-sphinx-theme 0.17 puts a second search field in a header bar above the book
      # theme's own unless this is set explicitly: that bar costs 64 px of every screen.
      navbar_persistent: []
