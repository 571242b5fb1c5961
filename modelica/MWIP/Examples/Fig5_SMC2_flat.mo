within MWIP.Examples;
model Fig5_SMC2_flat "Fig. 5: SMC2, mu1 = 1.5, mu2 = 0.01, mu3 = 0.05, flat ground"
  extends MWIP.Examples.SMC2Loop(alpha = 0.0);
  annotation(experiment(StartTime = 0, StopTime = 20, Interval = 0.001, Tolerance = 1e-8));
end Fig5_SMC2_flat;
