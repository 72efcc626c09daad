#!/usr/bin/env python3
"""`pile-retrieval bench`: runs cli/bench.py (--help documents it)."""

import sys

from pile_retrieval.cli.bench import main

if __name__ == "__main__":
    sys.exit(main())
