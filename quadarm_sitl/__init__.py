"""quadarm-sitl: the bridge. The paper's controller as the firmware stand-in, the runs
(in-process and over the wire), the summary and the command line."""

__version__ = "0.1.0"
