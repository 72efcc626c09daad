#!/usr/bin/env python3
"""`pile-retrieval run`: the command line of pile_retrieval.cli.run_episode (--help documents it)."""

import sys

from pile_retrieval.cli.run_episode import main

if __name__ == "__main__":
    sys.exit(main())
