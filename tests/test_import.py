import doctest
import importlib
import subprocess
import sys

import pytest

PACKAGES = (
    "nrmm.battery",
    "nrmm.signals",
    "nrmm.lab",
    "nrmm.cycles",
    "nrmm.powertrain",
    "nrmm.control",
    "nrmm.simulation",
    "nrmm.studies",
    "nrmm.reporting",
)


@pytest.mark.slow
def test_import_nrmm_does_not_import_heavy_dependencies():
    code = (
        f"import sys, nrmm, nrmm.cli.main, {', '.join(PACKAGES)}; "
        "print(sorted(m for m in ('pybamm', 'matplotlib') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


@pytest.mark.parametrize("name", [*PACKAGES, "nrmm.control.registry"])
def test_package_docstring_examples_run(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0 and result.failed == 0


@pytest.mark.parametrize("name", PACKAGES)
def test_each_package_exports_5_to_15_documented_names(name):
    module = importlib.import_module(name)
    exported = module.__all__
    assert 5 <= len(exported) <= 15
    for attr in exported:
        assert hasattr(module, attr), f"{name}.{attr}"
        assert f"``{attr}``" in module.__doc__, f"{name}: {attr} is not listed in the docstring"
