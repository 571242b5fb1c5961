within MWIP.Controllers;
partial block PartialNominal "Nominal model (Table I, Table II 'nominal', alpha = 0) and the measured inputs shared by the controllers"
  import MWIP.Units.*;
  parameter Mass m_w = 29.0 "nominal wheel mass (Table I)";
  parameter MomentOfInertia I_w = 0.6 "nominal wheel moment of inertia (Table I)";
  parameter Length r = 0.254 "nominal wheel radius (Table I)";
  parameter Length l = 0.267 "nominal axle to body centre-of-gravity length (Table I)";
  parameter Acceleration g = 9.81 "nominal gravitational acceleration";
  parameter Mass m_b = 137.6 "nominal body mass (Table II, nominal)";
  parameter MomentOfInertia I_b = 35.0 "nominal body moment of inertia about its CoG (Table II, nominal)";
  parameter RotationalDampingConstant D_w = 3.3 "nominal ground viscous resistance (Table III mean)";
  parameter RotationalDampingConstant D_b = 0.1 "nominal drive-train viscous resistance (Table III mean)";
  // eq. (2) of the nominal model ("hat" quantities); flat ground, so no Mt
  final parameter MomentOfInertia m11 = (m_b + m_w)*r^2 + I_w "m^11, eq. (2)";
  final parameter MomentOfInertia m12 = m_b*l*r "m^12, eq. (2)";
  final parameter MomentOfInertia m22 = m_b*l^2 + I_b "m^22, eq. (2)";
  final parameter Torque G_b = m_b*g*l "G^_b, eq. (2)";

  // every controller has the same inputs as its FMU, so that they can be swapped in a loop
  input Angle th_w "measured wheel rotation angle (used by SMC2 and the PID)";
  input Angle th_b "measured body inclination";
  input AngularVelocity dth_w "measured wheel rotation rate";
  input AngularVelocity dth_b "measured body inclination rate";
  input AngularVelocity dth_w_ref "desired wheel rate dth_w*";
  output Torque tau "motor torque command";
end PartialNominal;
