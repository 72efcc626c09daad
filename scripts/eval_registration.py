#!/usr/bin/env python3
"""`pile-retrieval registration`: runs cli/eval_registration.py (--help documents it)."""

import sys

from pile_retrieval.cli.eval_registration import main

if __name__ == "__main__":
    sys.exit(main())
