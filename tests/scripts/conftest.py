"""The command line a test module of this folder drives: the cli module behind its SCRIPT."""

import importlib

import pytest


@pytest.fixture(scope="module")
def cli(request):
    """pile_retrieval.cli.<name> of the test module's SCRIPT (scripts/<name>.py)."""
    return importlib.import_module("pile_retrieval.cli." + request.module.SCRIPT.stem)
