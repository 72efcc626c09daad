#!/usr/bin/env python3
"""`pile-retrieval bench-registration`: runs cli/bench_registration.py (--help documents it)."""

import sys

from pile_retrieval.cli.bench_registration import main

if __name__ == "__main__":
    sys.exit(main())
