"""The examples in the public docstrings run and print what they say."""

import doctest
import importlib
import pkgutil

import pytest

import nmsim

MODULES = sorted(m.name for m in pkgutil.walk_packages(nmsim.__path__, "nmsim.")
                 if not m.name.endswith("__main__") and ".bench" not in m.name)


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    mod = importlib.import_module(name)
    result = doctest.testmod(mod, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0, f"{result.failed} doctest(s) failed in {name}"


def test_there_are_examples():
    finder = doctest.DocTestFinder()
    n = sum(len([t for t in finder.find(importlib.import_module(m)) if t.examples]) for m in MODULES)
    assert n >= 15
