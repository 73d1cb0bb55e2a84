"""The flight log: the recorder (MCAP, written during the run), its reader (finished and
cut-short files), the exports to the field's formats, and the recovery of a cut log.
None of it needs Pinocchio to read a log."""
