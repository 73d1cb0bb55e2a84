"""The command line's commands, by what they act on: `flight` (run, sim, controller),
`logs` (analyze, export, recover), `sweeps` (sweep, tune), `conformance`, `scenarios`; and
what the flight commands share, by job: `options` (the run options and their parsing),
`loading` (the configuration and the controller, their one-line errors), `signals` (the
signals that end a run), `recording` (the flight log and the live view), `printing` (the
progress bar, the end-of-run print and the exit status)."""
