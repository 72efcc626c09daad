#!/usr/bin/env python3
"""`pile-retrieval sweep`: runs cli/evaluate_planners.py (--help documents it)."""

import sys

from pile_retrieval.cli.evaluate_planners import main

if __name__ == "__main__":
    sys.exit(main())
