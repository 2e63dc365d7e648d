"""scripts/avx2_kernels.sh: the shell scripts' AVX2 kernel settings are twin.cpu_kernels.AVX2_KERNELS."""

from __future__ import annotations

import subprocess
from pathlib import Path

from twin.cpu_kernels import AVX2_KERNELS

ROOT = Path(__file__).resolve().parents[2]
USERS = ("final_fit.sh", "survey_hold.sh", "view_input.sh", "view_input_dagger.sh")


def test_sourcing_it_sets_exactly_the_pinned_kernels():
    names = " ".join(AVX2_KERNELS)
    script = f'. "{ROOT / "scripts" / "avx2_kernels.sh"}"; for n in {names}; do printf "%s=%s\\n" "$n" "${{!n}}"; done'
    out = subprocess.run(["bash", "-c", script], capture_output=True, text=True, check=True,
                         env={"PATH": "/usr/bin:/bin"}).stdout
    assert dict(line.split("=", 1) for line in out.splitlines()) == AVX2_KERNELS


def test_the_closed_loop_scripts_source_it_and_keep_no_copy():
    for name in USERS:
        text = (ROOT / "scripts" / name).read_text()
        assert '. "$HERE/avx2_kernels.sh"' in text, name
        assert "OPENBLAS_CORETYPE=" not in text and "NPY_DISABLE_CPU_FEATURES=" not in text, name
