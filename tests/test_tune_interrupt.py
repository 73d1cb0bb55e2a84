"""A tune stopped by a signal that lands inside a storage call: the trials still flying
are left RUNNING (the study's session is broken) and the interrupt goes on to end the
command as an interrupt; `open_study` marks them failed on the next open."""

from __future__ import annotations

import optuna

from quadarm_sitl.sweeps.tune import _fail_unfinished


def test_unfinished_trials_fail_or_wait_for_the_next_open(tmp_path):
    storage = f"sqlite:///{tmp_path / 'study.db'}"
    study = optuna.create_study(storage=storage, study_name="t")
    numbers = [study.ask().number for _ in range(2)]
    _fail_unfinished(study, numbers[:1])                 # a healthy session: told
    states = [t.state for t in study.get_trials(deepcopy=False)]
    assert states == [optuna.trial.TrialState.FAIL, optuna.trial.TrialState.RUNNING]

    def broken(*_a, **_k):                               # as after the interrupted call
        raise optuna.exceptions.StorageInternalError("database is locked")
    study.tell = broken
    _fail_unfinished(study, numbers[1:])                 # no exception: the interrupt stays
    again = optuna.load_study(storage=storage, study_name="t")
    assert again.trials[1].state == optuna.trial.TrialState.RUNNING
