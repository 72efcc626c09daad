#!/usr/bin/env python3
"""`pile-retrieval bench-planner`: runs cli/bench_planner.py (--help documents it)."""

import sys

from pile_retrieval.cli.bench_planner import main

if __name__ == "__main__":
    sys.exit(main())
