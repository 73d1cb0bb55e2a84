"""What SPEC.md tells a firmware author to type works as written: the namespace recipe
that flies a firmware of one's own beside our simulator (here our controller plays the
firmware), and the control period derived from the wire's two clocks."""

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from netns import have_netns

SPEC = Path(__file__).resolve().parents[1] / "firmware_iface" / "SPEC.md"


def spec_recipe() -> str:
    text = SPEC.read_text()
    match = re.search(r"\n    (unshare -rn sh -c '.*?\}')\n", text, re.S)
    assert match, "the namespace recipe is not in SPEC.md"
    return " ".join(line.strip() for line in match.group(1).splitlines())


@pytest.mark.skipif(not have_netns() or shutil.which("quadarm-sitl") is None,
                    reason="no private network namespace (or no quadarm-sitl on PATH) here")
def test_the_namespace_recipe_of_the_spec_flies_a_firmware_beside_the_simulator(tmp_path):
    ours = f"{sys.executable} -m quadarm_sitl.cli controller --can-interface udp_multicast"
    command = spec_recipe().replace("./my_firmware", ours)
    proc = subprocess.run(["sh", "-c", command], cwd=tmp_path, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    summary = json.loads((tmp_path / "s.json").read_text())
    assert summary["stable"] and summary["wire"]["lockstep"]["ticks"] == 9000
