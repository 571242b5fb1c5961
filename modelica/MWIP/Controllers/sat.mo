within MWIP.Controllers;
function sat "Saturation replacing sgn in the sliding-mode laws: sat(v) = v for |v| <= 1, else sgn(v)"
  input Real v;
  output Real y;
algorithm
  // sat is continuous (only its slope jumps at |v| = 1), so no event is needed: noEvent
  // keeps the integrator from restarting at every boundary-layer crossing
  y := noEvent(if v > 1 then 1 elseif v < -1 then -1 else v);
end sat;
