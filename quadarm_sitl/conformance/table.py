"""The conformance table: printed (one block per rule) and as JSON."""

from __future__ import annotations

import json
import textwrap
from pathlib import Path


def format_table(rows: list[dict], command: list[str]) -> str:
    width = 100
    out = [f"conformance of: {' '.join(command)}", ""]
    out.append(f"{'result':<6}  {'rule':<12} {'case':<11} what the rule asks")
    out.append("-" * width)
    for r in rows:
        out.append(f"{r['result']:<6}  {r['rule']:<12} {r['case']:<11} {r['title']}")
        for label, text in (("sent", r["sent"]), ("did", r["did"])):
            out += textwrap.wrap(text, width, initial_indent=f"{'':<8}{label + ':':<6}",
                                 subsequent_indent=" " * 14)
    out.append("-" * width)
    failed = [r["rule"] for r in rows if r["result"] == "FAIL"]
    skipped = [r["rule"] for r in rows if r["result"] == "SKIP"]
    passed = sum(r["result"] == "PASS" for r in rows)
    line = f"{passed} of {len(rows)} rules pass"
    if failed:
        line += f"; FAILED: {', '.join(failed)}"
    if skipped:
        line += f"; not judged: {', '.join(skipped)}"
    out.append(line)
    return "\n".join(out)


def write_json(rows: list[dict], command: list[str], path: str | Path) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    doc = {"command": command, "passed": not any(r["result"] == "FAIL" for r in rows),
           "rules": rows}
    path.write_text(json.dumps(doc, indent=2) + "\n")
