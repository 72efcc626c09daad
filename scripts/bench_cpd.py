#!/usr/bin/env python3
"""`pile-retrieval bench-cpd`: the command line of pile_retrieval.cli.bench_cpd (--help documents it)."""

import sys

from pile_retrieval.cli.bench_cpd import main

if __name__ == "__main__":
    sys.exit(main())
