within MWIP.Examples;
model Fig5_SMC2_down5 "Fig. 5: SMC2, 5 deg downhill"
  extends MWIP.Examples.SMC2Loop(alpha = -5.0/180*3.141592653589793);
  annotation(experiment(StartTime = 0, StopTime = 20, Interval = 0.001, Tolerance = 1e-8));
end Fig5_SMC2_down5;
