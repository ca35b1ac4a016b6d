"""``python -m lmlib.labs``: the parity table; ``--record`` also writes it to lmlib/data.

``--record [PATH]`` needs all three toolchains; it writes ``labs_parity.json`` (or PATH),
the record the appendix shows and ``tests/test_labs.py`` checks against fresh runs.
``--sources DIR`` copies the programs instead.
"""

from __future__ import annotations

import argparse

from . import copy_sources, format_table, make_record, parity_table, record_path, write_record

parser = argparse.ArgumentParser(prog="python -m lmlib.labs", description=__doc__.splitlines()[0])
parser.add_argument("--sources", metavar="DIR", help="copy the C++, Java and MATLAB programs into DIR")
parser.add_argument("--record", metavar="PATH", nargs="?", const=True, default=None,
                    help="also write the table, toolchain versions and date to PATH "
                         f"(default: {record_path()})")
args = parser.parse_args()
if args.sources:
    for path in copy_sources(args.sources):
        print(path)
else:
    rows = parity_table()
    print(format_table(rows))
    if args.record is not None:
        record = make_record(rows)
        written = write_record(record, record_path() if args.record is True else args.record)
        print(f"\nrecorded {len(rows)} rows, {record['date']}, {record['toolchains']} -> {written}")
