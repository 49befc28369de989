"""The layering of docs/contracts.md: morphgym never imports torch."""

import subprocess
import sys


def test_morphgym_does_not_import_torch():
    """Importing morphgym and running its collection code loads no torch module."""
    code = (
        "import sys, morphgym, morphgym.collect, morphgym.inspection, morphgym.demo; "
        "print([m for m in sys.modules if m == 'torch' or m.startswith('torch.')])"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout
