within MWIP.Controllers;
block SMC1 "First sliding-mode velocity controller: s = lam1 (x1 - x^1*) + lam2 (x2 - x^2*) + x3 (5), tau from (15)"
  import MWIP.Units.*;
  extends MWIP.Controllers.PartialSMC;
  parameter InverseTime lam1 = 5.0 "SMC1 sliding-surface gain on th_b (5)";
  parameter DimensionlessGain lam2 = 0.1 "SMC1 sliding-surface gain on dth_w (5)";
  parameter DimensionlessGain beta1 = 0.1 "SMC1 bound on the input-gain uncertainty |Delta| (13)";
  Angle x1_hat_star "nominal equilibrium inclination x^1* (6): G^_b sin(x^1*) = D^_w x^2*";
equation
  x1_hat_star = asin(D_w*dth_w_ref/G_b);
  s = lam1*(th_b - x1_hat_star) + lam2*(dth_w - dth_w_ref) + dth_b;
  w = lam2;
  v = lam1*dth_b;
  beta = beta1;
end SMC1;
