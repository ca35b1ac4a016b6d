# The Pythons and machines where the course runs: the fast part of the suite (no notebooks,
# nothing marked slow, browser or toolchain) on Python 3.10 to 3.13, on x86-64 Linux and on
# arm64 macOS, whose CPUs round the last bits of sin, cos and BLAS products differently from
# the machine that stored the outputs; then the whole suite once, as the README says
# (ci.yml: `.ci/run` on Linux with Python 3.11). pyproject.toml's requires-python and ruff's
# target-version name the oldest of these Pythons.
name: tests

on:
  push:
    branches: [main]
  pull_request:
  workflow_dispatch:

permissions:
  contents: read

jobs:
  fast:
    name: fast tests (${{ matrix.os }}, Python ${{ matrix.python }})
    runs-on: ${{ matrix.os }}
    timeout-minutes: 45
    strategy:
      fail-fast: false
      matrix:
        os: [ubuntu-latest, macos-14]
        python: ["3.10", "3.11", "3.12", "3.13"]
    steps:
      - uses: actions/checkout@v5
      - uses: actions/setup-python@v6
        with:
          python-version: ${{ matrix.python }}
          cache: pip
      - name: Debian packages (.ci/apt-packages)
        if: runner.os == 'Linux'
        run: |
          sudo apt-get update -qq
          grep -v '^\s*#' .ci/apt-packages | xargs sudo DEBIAN_FRONTEND=noninteractive \
            apt-get install -y -qq --no-install-recommends
      - name: Python packages (requirements.txt)
        run: |
          python -m pip install --upgrade pip
          pip install -r requirements.txt
      - name: Fast tests
        # CI=true makes the grader's sandbox tests fail rather than skip without bubblewrap;
        # macOS has none (the grader's sandbox is Linux-only), so there they skip, saying why.
        env:
          CI: ${{ runner.os == 'Linux' && 'true' || '' }}
        run: pytest tests -m "not slow and not browser and not toolchain"

  full:
    needs: fast
    uses: ./.github/workflows/ci.yml
