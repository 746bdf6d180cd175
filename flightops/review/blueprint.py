"""The layout the review recording opens with: the 3D scene beside the time series, the flight
modes as a state timeline and the events as a text log."""

from __future__ import annotations

import rerun.blueprint as rrb

from flightops.review.recording import TIMELINE


def build_blueprint(has_link: bool = True, has_separation: bool = False) -> rrb.Blueprint:
    """The review's default blueprint (it refers to the entity layout of :mod:`.recording`); a fleet's review
    (:mod:`.fleet`) adds a first tab with each pair's separation against the bound."""

    def series(origin: str, name: str) -> rrb.TimeSeriesView:
        return rrb.TimeSeriesView(origin=origin, name=name)

    position = rrb.Vertical(*(series(f"plots/position/{a}", f"{a} (m): desired vs flown") for a in "xyz"), name="position")
    velocity = rrb.Vertical(*(series(f"plots/velocity/{a}", f"v{a} (m/s): desired vs flown") for a in "xyz"),
                            name="velocity")
    attitude = rrb.Vertical(series("plots/thrust", "thrust (N): commanded vs measured"),
                            series("plots/roll", "roll (rad): commanded vs measured"),
                            series("plots/pitch", "pitch (rad): commanded vs measured"), name="thrust, attitude")
    tabs = [rrb.Vertical(series("plots/separation", "separation (m): each pair, horizontal while vertically close, "
                                                     "and the bound"), name="separation")] if has_separation else []
    tabs += [position, velocity, rrb.Vertical(series("plots/error", "tracking error (m)"), name="error"), attitude]
    if has_link:
        tabs.append(rrb.Vertical(series("plots/link/rate", "link rate (Hz)"),
                                 series("plots/link/latency", "link latency (s)"),
                                 series("plots/link/state_delay", "state delay above the fastest (s)"), name="link"))
    scene = rrb.Spatial3DView(origin="/", name="flight", contents=["+ world/**", "+ flights/**"])
    left = rrb.Vertical(scene, rrb.StateTimelineView(origin="modes", name="flight mode"),
                        rrb.TextLogView(origin="events", name="events"), row_shares=[6, 1, 2])
    return rrb.Blueprint(rrb.Horizontal(left, rrb.Tabs(*tabs), column_shares=[3, 2]),
                         rrb.TimePanel(timeline=TIMELINE), collapse_panels=False)
