"""The public Python API of DESIGN.md section 8, checked by the shared tool beside the repository."""

import subprocess
import sys
from pathlib import Path

import pytest

CHECK_API = Path(__file__).resolve().parents[2] / "shared" / "tools" / "check_api.py"


@pytest.mark.skipif(not CHECK_API.exists(), reason="shared/tools/check_api.py is not beside the repository")
def test_check_api_reports_every_name_ok():
    done = subprocess.run([sys.executable, str(CHECK_API)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "MISSING" not in done.stdout and done.stdout.count("ok ") >= 10
