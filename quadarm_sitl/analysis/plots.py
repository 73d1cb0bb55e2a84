"""Figures of a flight, from its log alone: the paper's (Figs. 4-10,
quadarm_sitl.analysis.paper_figures), where the EE error comes from
(quadarm_sitl.analysis.split_figure), the wire's (quadarm_sitl.analysis.wire_figure) and the
world's (quadarm_sitl.analysis.world_figure: wind, forces, payload).

`write_plots(log, out_dir)` writes one PNG per figure whose topics the log holds and
returns their paths. Logs cut short (fewer messages) and diverged runs (a short time axis)
give shorter curves, not errors; a missing topic skips the figures that need it; a
figure that fails for any other reason is skipped with a warning, so one bad figure does
not cost the others.
"""

from __future__ import annotations

import warnings
from pathlib import Path

from quadarm_sitl.analysis.figure_kit import plt
from quadarm_sitl.analysis.paper_figures import (fig4_path3d, fig5_clik_errors,
                                                 fig6_ee_orientation, fig6_ee_position,
                                                 fig7_tracking_errors, fig8_rotor_thrusts,
                                                 fig9_joint_torques, fig10_inertia_norm)
from quadarm_sitl.analysis.split_figure import ee_error_split_figure
from quadarm_sitl.analysis.wire_figure import wire_health
from quadarm_sitl.analysis.world_figure import world_figure
from quadarm_sitl.flightlog.reader import FlightLog

FIGURES = (fig4_path3d, fig5_clik_errors, fig6_ee_position, fig6_ee_orientation,
           fig7_tracking_errors, ee_error_split_figure, fig8_rotor_thrusts, fig9_joint_torques,
           fig10_inertia_norm, wire_health, world_figure)


def write_plots(log: FlightLog, out_dir: Path) -> list[Path]:
    """Write the figures the log has data for into out_dir; return their paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for figure in FIGURES:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)   # all-NaN slices and the like
                path = figure(log, out)
        except Exception as exc:          # one bad figure must not cost the others
            plt.close("all")
            warnings.warn(f"{figure.__name__}: not drawn ({type(exc).__name__}: {exc})",
                          stacklevel=2)
            continue
        if path is not None:
            written.append(path)
    return written
