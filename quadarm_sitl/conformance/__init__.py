"""`quadarm-sitl conformance -- COMMAND ...`: fly a controller command of any make through
the protocol's cases (firmware_iface/SPEC.md) against the simulator, one fresh pair per
case, and judge each rule (docs/conformance.md).

- `runner`: one case: its run file, the simulator and the command as children, their
  exit times, the simulator's summary;
- `cases`: the cases and the rules, each judged from the summary and the exit times;
- `table`: the printed table and the JSON.
"""

from quadarm_sitl.conformance.cases import CASES, RULES, run_conformance

__all__ = ["CASES", "RULES", "run_conformance"]
