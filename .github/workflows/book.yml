# Build the book exactly as the test suite does (tests/test_book_build.py: `jupyter-book
# build -W -n --keep-going`, so a warning or a cell error fails the build) and publish it on
# GitHub Pages from the default branch.
#
# Enable Pages BEFORE the first push: Settings > Pages > Source: "GitHub Actions". If it is
# not enabled, the "GitHub Pages is enabled" step fails and the next step says what to do
# (enable it, then re-run this workflow: Actions > book > Re-run all jobs). Deploys run
# from the default branch only: the github-pages environment rejects tags by default, so a
# release tag (v0.1.0, ...) is pushed for the notebooks' install cells, not to publish.
name: book

on:
  push:
    branches: [main]
  workflow_dispatch:

permissions:
  contents: read

# One deployment at a time; a running one is allowed to finish.
concurrency:
  group: pages
  cancel-in-progress: false

jobs:
  build:
    runs-on: ubuntu-24.04
    timeout-minutes: 60
    permissions:
      contents: read
      pages: read
    steps:
      - uses: actions/checkout@v5
      - name: GitHub Pages is enabled
        id: pages
        uses: actions/configure-pages@v6
      - name: What to do when Pages is not enabled
        if: failure() && steps.pages.outcome == 'failure'
        run: |
          echo "::error title=GitHub Pages is not enabled::Settings > Pages > Source: GitHub Actions, then re-run this workflow (Actions > book > Re-run all jobs)."
          exit 1
      - uses: actions/setup-python@v6
        with:
          python-version: "3.11"
          cache: pip
      - name: Debian packages the book build needs
        # Graphviz's dot renders the diagrams; DejaVu is the figures' font. Nothing else of
        # .ci/apt-packages (browsers, compilers, Octave are for the tests, not the book).
        run: |
          sudo apt-get update -qq
          sudo DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
            graphviz fonts-dejavu-core
      - name: Python packages (requirements.txt)
        run: |
          python -m pip install --upgrade pip
          pip install -r requirements.txt
      - name: Build the book
        run: jupyter-book build -W -n --keep-going .
      - uses: actions/upload-pages-artifact@v4
        with:
          path: _build/html

  deploy:
    needs: build
    if: github.ref == format('refs/heads/{0}', github.event.repository.default_branch)
    runs-on: ubuntu-24.04
    permissions:
      pages: write
      id-token: write
    environment:
      name: github-pages
      url: ${{ steps.deployment.outputs.page_url }}
    steps:
      - id: deployment
        uses: actions/deploy-pages@v5
