#!/usr/bin/env python3
"""`pile-retrieval perception`: the command line of pile_retrieval.cli.eval_perception (--help documents it)."""

import sys

from pile_retrieval.cli.eval_perception import main

if __name__ == "__main__":
    sys.exit(main())
