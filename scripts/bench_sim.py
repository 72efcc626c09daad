#!/usr/bin/env python3
"""`pile-retrieval bench-sim`: runs cli/bench_sim.py (--help documents it)."""

import sys

from pile_retrieval.cli.bench_sim import main

if __name__ == "__main__":
    sys.exit(main())
