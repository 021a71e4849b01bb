"""Every name a package exports in `__all__` exists (mink once forgot one and no test noticed)."""

from __future__ import annotations

import importlib

import pytest

PACKAGES = ["controller", "sim", "policies", "server", "server.io", "server.loop",
            "server.operators", "server.operators.bridges", "server.cli", "console", "recordings",
            "recordings.dataset"]


@pytest.mark.parametrize("package", PACKAGES)
def test_every_exported_name_imports(package):
    module = importlib.import_module(package)
    for name in getattr(module, "__all__", []):
        assert hasattr(module, name), f"{package}.__all__ lists {name!r} but it does not exist"
