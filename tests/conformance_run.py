"""Runs `quadarm-sitl conformance` against a controller command; the tests' shared helper."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).parent
OPTIONS = ["--can-interface", "udp_multicast", "--scenario", "builtin:short_hop"]
OURS = [sys.executable, "-m", "quadarm_sitl.cli", "controller", *OPTIONS, "--mode", "{mode}"]


def conformance(tmp_path: Path, command: list[str], *options: str, timeout: float = 300):
    out = tmp_path / "table.json"
    proc = subprocess.run([sys.executable, "-m", "quadarm_sitl.cli", "conformance", *options,
                           "--json", str(out), "--", *command],
                          capture_output=True, text=True, timeout=timeout)
    table = json.loads(out.read_text()) if out.exists() else None
    assert table is not None, proc.stdout + proc.stderr
    results = {r["rule"]: r["result"] for r in table["rules"]}
    return proc, table, results
