#!/usr/bin/env python3
"""`pile-retrieval grasp-metric`: runs cli/evaluate_grasp_metric.py (--help documents it)."""

import sys

from pile_retrieval.cli.evaluate_grasp_metric import main

if __name__ == "__main__":
    sys.exit(main())
