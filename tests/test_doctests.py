"""The examples in the package's docstrings run and print what they show (doctest)."""

from __future__ import annotations

import doctest
import importlib
import pkgutil

import pytest

import faceskin

MODULES = sorted(m.name for m in pkgutil.walk_packages(faceskin.__path__, "faceskin.")
                 if not m.name.startswith("faceskin.cli"))


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    mod = importlib.import_module(name)
    res = doctest.testmod(mod, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE, verbose=False)
    assert res.failed == 0, f"{name}: {res.failed} of {res.attempted} examples failed"


def test_the_model_has_examples():
    """At least the model's modules show how they are called (so the test above can fail)."""
    n = sum(doctest.testmod(importlib.import_module(m), optionflags=doctest.ELLIPSIS, report=False).attempted
            for m in MODULES if m.startswith("faceskin.model."))
    assert n >= 10
