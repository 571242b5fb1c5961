"""A controller as a third party would export it with vanilla pythonfmu (FMI 2.0): its own names
(theta_deg, omega_w, omega_b -> u), angles in degrees, no units declared (pythonfmu 0.7 has none).

The law is the LQR's, tau = tau_eq - (K1 (th - x1) + K2 (w - x2) + K3 (wb - x3)), with the design
numbers written in by tests/test_swap_foreign.py (``@GAINS@``); ``u`` is computed when read, so it
answers the inputs just set (as an FMU that gives its outputs in Initialization Mode)."""
import math

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real

GAINS = @GAINS@
RAD = math.pi / 180.0


class ForeignLQR(Fmi2Slave):
    author = "a third party"
    description = "LQR on degrees (a foreign controller for mwip-fmi's --swap --map)"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.theta_deg = 0.0
        self.omega_w = 0.0
        self.omega_b = 0.0
        for name, value in GAINS.items():
            setattr(self, name, value)
            self.register_variable(Real(name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed))
        for name in ("theta_deg", "omega_w", "omega_b"):
            self.register_variable(Real(name, causality=Fmi2Causality.input))
        self.register_variable(Real("u", causality=Fmi2Causality.output, getter=self.law))

    def law(self):
        g = self
        return g.tau_eq - (g.K1 * (self.theta_deg * RAD - g.x1_eq) + g.K2 * (self.omega_w * RAD - g.x2_eq)
                           + g.K3 * (self.omega_b * RAD - g.x3_eq))

    def do_step(self, current_time, step_size):
        return True
