"""The five studies of Section V-A as runner :class:`~flightops.montecarlo.runner.Study` objects.

==============  ======================================================  =========================
study           what one run is                                         sets (``--runs`` each)
==============  ======================================================  =========================
``risk``        a random pass by an obstacle (Fig. 3, fits lambda)      one
``robustness``  plan + Table I flight (Figs. 4-7, Fig. 13's tilt)       one: the spec's planner
``success``     plan + flight, success = no collision, all targets      plain PRM; per P_adm the
                (Fig. 8)                                                paper's planner (links
                                                                        off) and ours (links on)
``coverage``    plan + flight, coverage efficiency (Fig. 9)             proposed, ideal, plain PRM
``controllers`` plan + flight with each outer loop                      NLH∞, PID
==============  ======================================================  =========================

A study with several sets runs sample ``j`` of every set with the same draws (see
:mod:`flightops.montecarlo.missions`), so ``--runs N`` gives ``N x sets`` runs in all.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from flightops.errors import InputError
from flightops.montecarlo import DEFAULT_RUNS, STUDY_NAMES  # noqa: F401 - re-exported
from flightops.montecarlo import missions, passes
from flightops.montecarlo.missions import MissionStudy, RunSet
from flightops.montecarlo.passes import RiskStudy
from flightops.montecarlo.runner import Study
from flightops.world import MissionSpec

#: the success study's allowable risks, as multiples of the spec's P_adm, when none are given
RISK_FACTORS = (0.5, 1.0, 2.0)
#: the latency study's latencies of the position source, s: none; 12 and 16 ms, what a PX4 vehicle's
#: 50 Hz position stream and a Crazyflie's Kalman estimate on its 100 Hz log stream carry (measured on
#: their SITL builds, docs/real-firmware.md); and beyond, to where the flights fail
LATENCIES = (0.0, 0.012, 0.016, 0.04, 0.08)
#: batches of plan-and-fly runs stay below this (memory: each vehicle keeps its positions)
MISSION_BATCH = 256
#: passes are short: larger batches
PASS_BATCH = 512


@dataclass(frozen=True)
class StudyOptions:
    """Options of a study (what the command line sets).

    controller : the outer loop of every study but ``controllers``; risks : P_adm values of the
    ``success`` study (None: the spec's times :data:`RISK_FACTORS`); latencies : the position
    source's latencies (s) of the ``latency`` study (None: :data:`LATENCIES`); target_probability : the
    ``risk`` study's collision probability per close approach; clearance_range : the ``risk``
    study's designed clearances, m; physics_rate_hz, control_rate_hz : Hz.
    """

    controller: str = "nlhinf"
    risks: tuple[float, ...] | None = None
    latencies: tuple[float, ...] | None = None
    target_probability: float = 0.05
    clearance_range: tuple[float, float] = (-0.25, 2.0)
    physics_rate_hz: float = 500.0
    control_rate_hz: float = 100.0

    def document(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}


def success_risks(spec: MissionSpec, options: StudyOptions) -> tuple[float, ...]:
    """The allowable risks the success study compares."""
    if options.risks:
        return tuple(float(r) for r in options.risks)
    return tuple(float(f"{spec.planner.allowable_risk * f:.6g}") for f in RISK_FACTORS)


def run_sets(name: str, spec: MissionSpec, options: StudyOptions) -> tuple[RunSet, ...]:
    """The sets of a plan-and-fly study (labels are CSV-safe: no commas)."""
    c = options.controller
    if name == "robustness":
        return (RunSet("proposed", "spec", None, c),)
    if name == "success":
        sets = [RunSet("plain-prm", "plain-prm", None, c)]
        for r in success_risks(spec, options):
            sets.append(RunSet(f"paper@{r:g}", "paper", r, c))
            sets.append(RunSet(f"risk-aware@{r:g}", "risk-aware", r, c))
        return tuple(sets)
    if name == "coverage":
        return (RunSet("proposed", "spec", None, c), RunSet("ideal", "plain-prm", None, c, "none"),
                RunSet("plain-prm", "plain-prm", None, c))
    if name == "controllers":
        return (RunSet("nlhinf", "spec", None, "nlhinf"), RunSet("pid", "spec", None, "pid"))
    if name == "latency":
        return tuple(RunSet(f"latency@{1e3 * s:g}ms", "spec", None, c, latency=float(s))
                     for s in (options.latencies or LATENCIES))
    raise ValueError(f"{name} is not a plan-and-fly study")


def make_context(name: str, spec: MissionSpec, options: StudyOptions):
    """The runner context of study ``name`` (a :class:`RiskStudy` or a :class:`MissionStudy`)."""
    if name not in STUDY_NAMES:
        raise InputError("STUDY", "", f"one of {', '.join(STUDY_NAMES)}", name)
    if name == "risk":
        if not passes.reachable_obstacles(spec):
            raise InputError(spec.source, "obstacles", "at least one obstacle whose top is above the workspace floor "
                                                       "(the risk study flies passes by obstacles)", "none")
        return RiskStudy(name, spec, clearance_range=tuple(options.clearance_range), controller=options.controller,
                         target_probability=options.target_probability, physics_rate_hz=options.physics_rate_hz,
                         control_rate_hz=options.control_rate_hz)
    return MissionStudy(name, spec, run_sets(name, spec, options), physics_rate_hz=options.physics_rate_hz,
                        control_rate_hz=options.control_rate_hz)


def study(name: str) -> Study:
    """The runner :class:`Study` of ``name``."""
    if name == "risk":
        return Study(name, None, passes.COLUMNS, batch=passes.batch, max_batch=PASS_BATCH)
    if name in STUDY_NAMES:
        return Study(name, None, missions.COLUMNS, batch=missions.batch, max_batch=MISSION_BATCH)
    raise InputError("STUDY", "", f"one of {', '.join(STUDY_NAMES)}", name)


def total_runs(context, runs: int) -> int:
    """Runs in all for ``runs`` per set."""
    return context.total_runs(runs) if isinstance(context, MissionStudy) else runs
