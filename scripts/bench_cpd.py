#!/usr/bin/env python3
"""`pile-retrieval bench-cpd`: runs cli/bench_cpd.py (--help documents it)."""

import sys

from pile_retrieval.cli.bench_cpd import main

if __name__ == "__main__":
    sys.exit(main())
