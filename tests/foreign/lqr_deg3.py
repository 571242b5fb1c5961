"""A controller as a third party would export it with vanilla pythonfmu3 (FMI 3.0): its own names
(theta_deg, omega_w, omega_b -> u), in degrees and revolutions per minute, with the units declared
in its UnitDefinitions (factor to SI).

The law is the LQR's, tau = tau_eq - (K1 (th - x1) + K2 (w - x2) + K3 (wb - x3)), with the design
numbers written in by tests/test_swap_foreign.py (``@GAINS@``); ``u`` is computed when read."""
import math

from pythonfmu3 import Fmi3Causality, Fmi3Slave, Fmi3Variability, Float64, Unit

GAINS = @GAINS@
RAD = math.pi / 180.0
RPM = 2 * math.pi / 60.0


class ForeignLQR3(Fmi3Slave):
    author = "a third party"
    description = "LQR on degrees and rpm (a foreign controller for mwip-fmi's --swap --map)"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.register_units([Unit("deg", rad=1, factor=RAD), Unit("rpm", rad=1, s=-1, factor=RPM),
                             Unit("deg/s", rad=1, s=-1, factor=RAD), Unit("N.m", kg=1, m=2, s=-2)])
        self.theta_deg = 0.0
        self.omega_w = 0.0
        self.omega_b = 0.0
        for name, value in GAINS.items():
            setattr(self, name, value)
            self.register_variable(Float64(name, causality=Fmi3Causality.parameter,
                                           variability=Fmi3Variability.fixed, start=value))
        for name, unit in (("theta_deg", "deg"), ("omega_w", "rpm"), ("omega_b", "deg/s")):
            self.register_variable(Float64(name, causality=Fmi3Causality.input, start=0.0, unit=unit))
        self.register_variable(Float64("u", causality=Fmi3Causality.output, unit="N.m", getter=self.law))

    def law(self):
        g = self
        return g.tau_eq - (g.K1 * (self.theta_deg * RAD - g.x1_eq) + g.K2 * (self.omega_w * RPM - g.x2_eq)
                           + g.K3 * (self.omega_b * RAD - g.x3_eq))

    def do_step(self, current_time, step_size):
        return True
