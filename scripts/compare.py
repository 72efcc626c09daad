#!/usr/bin/env python3
"""`pile-retrieval compare`: runs cli/compare.py (--help documents it)."""

import sys

from pile_retrieval.cli.compare import main

if __name__ == "__main__":
    sys.exit(main())
