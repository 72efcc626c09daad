#!/usr/bin/env python3
"""`pile-retrieval report`: runs cli/report.py (--help documents it)."""

import sys

from pile_retrieval.cli.report import main

if __name__ == "__main__":
    sys.exit(main())
