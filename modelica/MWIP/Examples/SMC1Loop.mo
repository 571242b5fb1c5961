within MWIP.Examples;
model SMC1Loop "Actual plant + continuous SMC1 on the nominal model, disturbances off"
  import MWIP.Units.*;
  parameter Angle alpha = 0.0 "ground slope (unknown to the controller)";
  parameter InverseTime lam1 = 5.0 "SMC1 sliding-surface gain on th_b (5)";
  parameter AngularVelocity dth_w_ref = 7.0 "desired wheel rate dth_w* (Section V)";
  MWIP.Plant plant(alpha = alpha, tau_ext = 0.0);
  MWIP.Controllers.SMC1 controller(lam1 = lam1, dth_w_ref = dth_w_ref);
equation
  connect(plant.th_w, controller.th_w);
  connect(plant.th_b, controller.th_b);
  connect(plant.dth_w, controller.dth_w);
  connect(plant.dth_b, controller.dth_b);
  connect(controller.tau, plant.tau);
  annotation(experiment(StartTime = 0, StopTime = 20, Interval = 0.001, Tolerance = 1e-8));
end SMC1Loop;
