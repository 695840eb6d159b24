import subprocess
import sys


def test_import_nrmm_does_not_import_heavy_dependencies():
    code = (
        "import sys, nrmm, nrmm.signals, nrmm.lab, nrmm.cli.main; "
        "print(sorted(m for m in ('pybamm', 'matplotlib') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
