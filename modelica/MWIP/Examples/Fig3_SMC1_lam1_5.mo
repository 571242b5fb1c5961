within MWIP.Examples;
model Fig3_SMC1_lam1_5 "Fig. 3 (and Fig. 4, 0 deg): SMC1, lam1 = 5, lam2 = 0.1, flat ground"
  extends MWIP.Examples.SMC1Loop(lam1 = 5.0, alpha = 0.0);
  annotation(experiment(StartTime = 0, StopTime = 20, Interval = 0.001, Tolerance = 1e-8));
end Fig3_SMC1_lam1_5;
