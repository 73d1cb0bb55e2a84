"""Post-flight analysis: everything computed from the flight log alone."""
