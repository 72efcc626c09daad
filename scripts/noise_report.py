#!/usr/bin/env python3
"""`pile-retrieval noise`: runs cli/noise_report.py (--help documents it)."""

import sys

from pile_retrieval.cli.noise_report import main

if __name__ == "__main__":
    sys.exit(main())
