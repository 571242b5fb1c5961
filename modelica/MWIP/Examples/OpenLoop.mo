within MWIP.Examples;
model OpenLoop "Plant alone under a piecewise-constant torque, for the comparison with the plant FMU"
  import MWIP.Units.*;
  // The torque is constant on [(i-1) T_hold, i T_hold): with T_hold a whole number of FMU
  // steps the FMU's zero-order hold reproduces it exactly, so the two results differ only
  // by integration error.  The levels keep the uncontrolled body near upright for 1 s.
  parameter Time T_hold = 0.1 "hold time of each torque level";
  parameter Torque tau_levels[10] = {150, 60, 30, 10, 20, 20, 30, 40, 30, 40} "torque levels, one per hold interval";
  parameter Torque tau_ext = 2.0 "constant external torque on the body (exercises the tau_ext input)";
  MWIP.Plant plant(alpha = 3.0/180*3.141592653589793, th_b0 = 0.1, dth_w0 = 2.0, tau_ext = tau_ext);
equation
  plant.tau = if time < T_hold then tau_levels[1]
    elseif time < 2*T_hold then tau_levels[2]
    elseif time < 3*T_hold then tau_levels[3]
    elseif time < 4*T_hold then tau_levels[4]
    elseif time < 5*T_hold then tau_levels[5]
    elseif time < 6*T_hold then tau_levels[6]
    elseif time < 7*T_hold then tau_levels[7]
    elseif time < 8*T_hold then tau_levels[8]
    elseif time < 9*T_hold then tau_levels[9]
    else tau_levels[10];
  annotation(experiment(StartTime = 0, StopTime = 1.0, Interval = 0.001, Tolerance = 1e-10));
end OpenLoop;
