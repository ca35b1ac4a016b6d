# The README's test command, after the README's set-up: the same steps as .ci/run, on
# GitHub's runner (Debian packages from .ci/apt-packages, requirements.txt, then pytest).
name: ci

# Called by tests.yml after its fast matrix (so a push runs the whole suite once), or by hand.
on:
  workflow_call:
  workflow_dispatch:

permissions:
  contents: read

jobs:
  test:
    runs-on: ubuntu-24.04
    timeout-minutes: 90
    steps:
      - uses: actions/checkout@v5
      - uses: actions/setup-python@v6
        with:
          python-version: "3.11"
      # .ci/run installs the Debian packages (as root: hence sudo), makes a fresh virtual
      # environment, installs requirements.txt into it and runs `pytest`.
      - name: .ci/run
        run: sudo env "PATH=$PATH" CI=true bash .ci/run
      - name: Keep the screenshots and build times
        if: always()
        uses: actions/upload-artifact@v6
        with:
          name: artifacts
          path: artifacts/
          if-no-files-found: ignore
