"""`quadarm-sitl scenarios [NAME]`: the built-in scenarios, a line each; with a name, that
scenario's file (to copy and edit: docs/scenarios.md documents every key)."""

from __future__ import annotations

import sys

from quadarm_sim.tomlcheck import ConfigError


def add_parser(sub) -> None:
    p = sub.add_parser("scenarios", help="list the built-in scenarios, or print one's file")
    p.add_argument("name", nargs="?", help="print this built-in scenario's TOML file "
                                           "(e.g. vertical_circle) to start your own from")
    p.set_defaults(func=cmd_scenarios)


def cmd_scenarios(args) -> int:
    from quadarm_sitl.config import BUILTIN, load_scenario
    from quadarm_sitl.config.files import BUILTIN_SCENARIOS
    if args.name:
        name = args.name.removeprefix("builtin:")
        if name not in BUILTIN_SCENARIOS:
            print(f"quadarm-sitl: no built-in scenario {args.name!r}; built-in: "
                  f"{', '.join(BUILTIN_SCENARIOS)}", file=sys.stderr)
            return 2
        print(BUILTIN[name].read_text(), end="")
        return 0
    width = max(len(n) for n in BUILTIN_SCENARIOS) + len("builtin:")
    for name in BUILTIN_SCENARIOS:
        try:
            s = load_scenario(BUILTIN[name])
        except ConfigError as exc:          # a broken packaged file: say so, list the rest
            print(f"{'builtin:' + name:<{width}}  (does not load: {exc})")
            continue
        print(f"{'builtin:' + name:<{width}}  {s.duration_s:5.1f} s  {s.trajectory.type:<9}  "
              f"{s.description}")
    print("\nfly one: quadarm-sitl run --scenario builtin:NAME; "
          "write your own: docs/scenarios.md")
    return 0
