#!/usr/bin/env python3
"""`pile-retrieval bench-registration`: the command line of pile_retrieval.cli.bench_registration (--help documents it)."""

import sys

from pile_retrieval.cli.bench_registration import main

if __name__ == "__main__":
    sys.exit(main())
