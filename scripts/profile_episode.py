#!/usr/bin/env python3
"""`pile-retrieval profile`: runs cli/profile_episode.py (--help documents it)."""

import sys

from pile_retrieval.cli.profile_episode import main

if __name__ == "__main__":
    sys.exit(main())
