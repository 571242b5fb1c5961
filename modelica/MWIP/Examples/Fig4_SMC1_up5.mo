within MWIP.Examples;
model Fig4_SMC1_up5 "Fig. 4: SMC1, lam1 = 5, 5 deg uphill"
  extends MWIP.Examples.SMC1Loop(lam1 = 5.0, alpha = 5.0/180*3.141592653589793);
  annotation(experiment(StartTime = 0, StopTime = 20, Interval = 0.001, Tolerance = 1e-8));
end Fig4_SMC1_up5;
