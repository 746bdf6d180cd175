"""System identification: a vehicle profile fitted to its own flight logs (``flightops identify``).

From logs of flights flown by the ground outer loop (attitude + thrust commands logged beside the
state), fit what the outer loop's design needs and a profile can hold: the mass (with the thrust
map trusted), the translational drag of eq. 3, the inner loop's attitude response (as an
effective roll/pitch inertia on the profile's own inner-loop model) and the loop's pure delay
(as ``sensor.latency``), each with a bootstrap 95 % interval, and a fit plot.

One job per module: :mod:`.flight_data` (logs -> aligned airborne segments), :mod:`.delayed_response`
(a linear model's response to a held, late command), :mod:`.attitude_fit`, :mod:`.translation_fit`,
:mod:`.bootstrap` (the intervals), :mod:`.identification` (the whole fit and the new profile),
:mod:`.fit_plot`. See ``docs/identify.md``.
"""

from flightops.identify.identification import Estimate, Identification, identified_profile, identify

__all__ = ["Estimate", "Identification", "identified_profile", "identify"]
