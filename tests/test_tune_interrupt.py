"""A tune stopped by a signal that lands inside a storage call: the broken session is
dropped and the trials still flying are told failed, so the study keeps no RUNNING trial
(and the interrupt goes on to end the command as an interrupt)."""

from __future__ import annotations

import optuna

from quadarm_sitl.sweeps.tune import _fail_unfinished


def test_unfinished_trials_are_failed_after_a_broken_storage_call(tmp_path):
    storage = f"sqlite:///{tmp_path / 'study.db'}"
    study = optuna.create_study(storage=storage, study_name="t")
    numbers = [study.ask().number for _ in range(2)]
    told, dropped = study.tell, []
    calls = {"n": 0}

    def tell_once_broken(*args, **kwargs):            # as after the interrupted call
        calls["n"] += 1
        if calls["n"] == 1:
            raise optuna.exceptions.StorageInternalError("database is locked")
        return told(*args, **kwargs)
    remove = study._storage.remove_session
    study._storage.remove_session = lambda: (dropped.append(True), remove())
    study.tell = tell_once_broken
    _fail_unfinished(study, numbers)
    again = optuna.load_study(storage=storage, study_name="t")
    assert [t.state for t in again.trials] == [optuna.trial.TrialState.FAIL] * 2
    assert dropped == [True]
