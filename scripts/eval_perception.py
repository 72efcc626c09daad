#!/usr/bin/env python3
"""`pile-retrieval perception`: runs cli/eval_perception.py (--help documents it)."""

import sys

from pile_retrieval.cli.eval_perception import main

if __name__ == "__main__":
    sys.exit(main())
