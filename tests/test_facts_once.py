"""Facts the code states once: the other places that need one import it, or a test holds
them equal to it (the shipped run file's [wire] defaults, the run options of the command
line and of the child processes)."""

from __future__ import annotations

import importlib

from quadarm_sitl.flight import metrics


def test_the_tune_reports_final_window_is_the_metrics_one(monkeypatch):
    import quadarm_sitl.sweeps.tune_report as tune_report
    monkeypatch.setattr(metrics, "FINAL_WINDOW_S", 7.0)
    try:
        labels = {key: label for key, label, *_ in importlib.reload(tune_report).METRICS}
        assert labels["ee_pos_err_final_m"] == "EE position error, last 7 s mean"
        assert labels["ee_rot_err_final_rad"] == "EE orientation error, last 7 s mean"
    finally:
        monkeypatch.undo()
        importlib.reload(tune_report)
