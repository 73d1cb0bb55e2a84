"""The command line's commands, by what they act on: `common` (options, configuration,
exit codes), `flight` (run, sim, controller), `logs` (analyze, export, recover)."""
