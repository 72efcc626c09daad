#!/usr/bin/env python3
"""`pile-retrieval leaderboard`: runs cli/leaderboard.py (--help documents it)."""

import sys

from pile_retrieval.cli.leaderboard import main

if __name__ == "__main__":
    sys.exit(main())
