"""The paper's Table I: the uncertainty its Monte Carlo studies draw, in one place.

The simulator draws from these (:mod:`flightops.sim.uncertainty`) and the NLH∞ design sizes its
disturbance and mass-error weights from them (:mod:`flightops.control.nlhinf`): one set of figures,
so the design is made for the world the studies fly. Table I prints "30 %" and "N(0.5N, 0.3)"
style figures only; how they become distributions is in :mod:`flightops.sim.uncertainty`.
"""

#: half-width of the uniform multiplicative error of the mass, the inertia and the drag
MASS = 0.30
INERTIA = 0.30
DRAG = 0.50
#: d_xi ~ N(0.5 N, 0.3 N) and d_eta ~ N(0.05 N·m, 0.05 N·m), for the paper vehicle
FORCE_MEAN = 0.5
FORCE_SIGMA = 0.3
TORQUE_MEAN = 0.05
TORQUE_SIGMA = 0.05
#: the paper vehicle the figures are for: forces scale with mass / PAPER_MASS, torques with Ixx / PAPER_IXX
PAPER_MASS = 0.75
PAPER_IXX = 4e-3
#: correlation time of the slowly varying disturbance (the simulator's gusts, ASSUMED), s
GUST_TIME_CONSTANT = 2.0
