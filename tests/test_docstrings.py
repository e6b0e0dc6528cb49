"""Every public function of grc.core documents its parameters in numpydoc form
(../shared/STYLE.md: python-control's docstring meta-test), so shapes and units are
written down where the pure logic is."""

from __future__ import annotations

import importlib
import inspect
import pkgutil

import pytest
from numpydoc.docscrape import FunctionDoc

import grc.core


def public_functions():
    for info in pkgutil.walk_packages(grc.core.__path__, "grc.core."):
        module = importlib.import_module(info.name)
        for name, obj in vars(module).items():
            if name.startswith("_") or not inspect.isfunction(obj) or obj.__module__ != module.__name__:
                continue
            yield pytest.param(obj, id=f"{module.__name__}.{name}")


def documented(func) -> set[str]:
    names = set()
    for param in FunctionDoc(func)["Parameters"]:
        names |= {n.strip().lstrip("*") for n in param.name.split(",")}
    return names


@pytest.mark.parametrize("func", list(public_functions()))
def test_public_core_function_documents_every_parameter(func):
    params = [p.lstrip("*") for p in inspect.signature(func).parameters if p not in ("self", "cls")]
    missing = [p for p in params if p not in documented(func)]
    assert not missing, f"{func.__module__}.{func.__name__}: undocumented parameters {missing}"


def test_the_meta_test_sees_the_core():
    assert len(list(public_functions())) >= 40
