#!/usr/bin/env python3
"""`pile-retrieval piles`: runs cli/make_piles.py (--help documents it)."""

import sys

from pile_retrieval.cli.make_piles import main

if __name__ == "__main__":
    sys.exit(main())
