#!/usr/bin/env python3
"""`pile-retrieval chaos`: runs cli/chaos_sweep.py (--help documents it)."""

import sys

from pile_retrieval.cli.chaos_sweep import main

if __name__ == "__main__":
    sys.exit(main())
