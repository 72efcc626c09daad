#!/usr/bin/env python3
"""`pile-retrieval bench-sim`: the command line of pile_retrieval.cli.bench_sim (--help documents it)."""

import sys

from pile_retrieval.cli.bench_sim import main

if __name__ == "__main__":
    sys.exit(main())
