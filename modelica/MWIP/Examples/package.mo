within MWIP;
package Examples "Open-loop test and the closed loops of Section V (Figs. 3-5), disturbances off"
  annotation(Documentation(info = "<html>
<p>All examples are deterministic: mean damping, no measurement noise, no tau1 pulse
(the FMU settings damping_random = noise_on = tau1_on = false). Initial state
x(0) = [-0.175, 0, 0], th_w(0) = 0 and dth_w* = 7 rad/s as in Section V.</p></html>"));
end Examples;
