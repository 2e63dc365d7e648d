"""Import discipline: twin, controllers, scenarios (the train verb included) and vla itself load without torch."""

import subprocess
import sys

CODE = """
import sys
import twin, twin.spec, scenarios, scenarios.cli, scenarios.commands.train, vla, vla.config
try:
    import controllers
except ModuleNotFoundError:
    pass
print(sorted(m for m in sys.modules if m == "torch" or m.startswith("torch.")))
"""


def test_no_torch_at_import_time():
    result = subprocess.run([sys.executable, "-c", CODE], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "[]"
