#!/usr/bin/env python3
"""`pile-retrieval run`: runs cli/run_episode.py (--help documents it)."""

import sys

from pile_retrieval.cli.run_episode import main

if __name__ == "__main__":
    sys.exit(main())
