"""Every docstring example of the library runs (they are the API reference's examples)."""

from __future__ import annotations

import doctest
import importlib
import pkgutil

import pytest

import mpcbuilder
import planner

MODULES = sorted(
    name
    for pkg in (mpcbuilder, planner)
    for _, name, _ in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + ".")
)


def test_the_walk_finds_the_library():
    assert {"mpcbuilder.switcher", "mpcbuilder.driving.traffic.step"} <= set(MODULES)


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples_run(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples failed in {name}"
