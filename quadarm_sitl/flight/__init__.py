"""One flight and what it is measured by: the in-process run, the desired EE trajectory,
the metrics, and the summary (its JSON and its printed form)."""
