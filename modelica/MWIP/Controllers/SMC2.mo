within MWIP.Controllers;
block SMC2 "Second sliding-mode velocity controller: s = mu1 z1 + z2 + mu2 z3 + mu3 z4 (32), tau from (38)"
  import MWIP.Units.*;
  extends MWIP.Controllers.PartialSMC;
  parameter InverseTime mu1 = 1.5 "SMC2 sliding-surface gain on th_b (32)";
  parameter InverseTime mu2 = 0.01 "SMC2 sliding-surface gain on the wheel-angle error (32)";
  parameter DimensionlessGain mu3 = 0.05 "SMC2 sliding-surface gain on the wheel-rate error (32)";
  parameter DimensionlessGain beta2 = 0.1 "SMC2 bound on the input-gain uncertainty |Delta~| (36)";
  parameter Angle th_w_ref0 = 0.0 "th_w_ref at the start time (0: the reference starts at th_w(0) = 0)";
  // integral of the reference, so that a time-varying dth_w* is handled (= dth_w* t if constant)
  Angle th_w_ref(start = th_w_ref0, fixed = true) "reference wheel angle, integral of dth_w_ref";
  // z = [th_b, th_b', th_w - th_w_ref, th_w' - dth_w*] (32)
  Angle z1 "z1 = th_b";
  AngularVelocity z2 "z2 = th_b'";
  Angle z3 "z3 = th_w - th_w_ref, the integral-like term that removes the steady error";
  AngularVelocity z4 "z4 = th_w' - dth_w*";
equation
  der(th_w_ref) = dth_w_ref;
  z1 = th_b;
  z2 = dth_b;
  z3 = th_w - th_w_ref;
  z4 = dth_w - dth_w_ref;
  s = mu1*z1 + z2 + mu2*z3 + mu3*z4;
  w = mu3;
  v = mu1*z2 + mu2*z4;
  beta = beta2;
end SMC2;
