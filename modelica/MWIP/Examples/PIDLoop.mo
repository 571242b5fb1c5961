within MWIP.Examples;
model PIDLoop "Actual plant + continuous cascaded PID baseline on the nominal model, disturbances off"
  import MWIP.Units.*;
  parameter Angle alpha = 0.0 "ground slope (unknown to the controller)";
  parameter AngularVelocity dth_w_ref = 7.0 "desired wheel rate dth_w* (Section V)";
  MWIP.Plant plant(alpha = alpha, tau_ext = 0.0);
  MWIP.Controllers.PID controller(dth_w_ref = dth_w_ref);
equation
  connect(plant.th_w, controller.th_w);
  connect(plant.th_b, controller.th_b);
  connect(plant.dth_w, controller.dth_w);
  connect(plant.dth_b, controller.dth_b);
  connect(controller.tau, plant.tau);
  annotation(experiment(StartTime = 0, StopTime = 20, Interval = 0.001, Tolerance = 1e-8));
end PIDLoop;
