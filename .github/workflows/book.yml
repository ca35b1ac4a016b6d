# Build the book exactly as the test suite does (tests/test_book_build.py: `jupyter-book
# build -W -n --keep-going`, so a warning or a cell error fails the build) and publish it on
# GitHub Pages. Settings > Pages > Source must be "GitHub Actions" (README: "Run your own
# copy of the course").
name: book

on:
  push:
    branches: [main]
    # A release tag (v0.1.0, ...) publishes the book whose install cells point at that tag.
    tags: ["v*"]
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
    steps:
      - uses: actions/checkout@v5
      - uses: actions/setup-python@v6
        with:
          python-version: "3.11"
          cache: pip
      - name: Debian packages (.ci/apt-packages)
        run: |
          sudo apt-get update -qq
          grep -v '^\s*#' .ci/apt-packages | xargs sudo DEBIAN_FRONTEND=noninteractive \
            apt-get install -y -qq --no-install-recommends
      - name: Python packages (requirements.txt)
        run: |
          python -m pip install --upgrade pip
          pip install -r requirements.txt
      - name: A release tag must match the package version
        # The install cell of every notebook pins the tag v<version> (tools/add_setup_cell.py),
        # so a tag that is not that version would publish a book whose cells install another.
        if: startsWith(github.ref, 'refs/tags/')
        env:
          TAG: ${{ github.ref_name }}
        run: |
          version=$(python tools/add_setup_cell.py --print-tag)
          test "$TAG" = "$version" || { echo "tag $TAG is not the package's $version" >&2; exit 1; }
      - name: Build the book
        run: jupyter-book build -W -n --keep-going .
      - uses: actions/upload-pages-artifact@v4
        with:
          path: _build/html

  deploy:
    needs: build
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
