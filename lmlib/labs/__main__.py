"""``python -m lmlib.labs``: the parity table, or ``--sources DIR`` to copy the programs."""

from __future__ import annotations

import argparse

from . import copy_sources, format_table, parity_table

parser = argparse.ArgumentParser(prog="python -m lmlib.labs", description=__doc__.splitlines()[0])
parser.add_argument("--sources", metavar="DIR", help="copy the C++, Java and MATLAB programs into DIR")
args = parser.parse_args()
if args.sources:
    for path in copy_sources(args.sources):
        print(path)
else:
    print(format_table(parity_table()))
