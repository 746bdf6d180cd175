"""The paper's Monte Carlo studies (Section V-A) as a tool: reproducible runs, local or on a cluster.

The names below are all the command line needs to build its parser; the studies themselves are
in :mod:`flightops.montecarlo.studies` (imported only when a study runs).
"""

#: the studies, in the order the command lists them
STUDY_NAMES = ("risk", "robustness", "success", "coverage", "controllers", "latency")
#: runs per set when ``--runs`` is not given
DEFAULT_RUNS = {"risk": 500, "robustness": 500, "success": 100, "coverage": 100, "controllers": 100,
                "latency": 100}
