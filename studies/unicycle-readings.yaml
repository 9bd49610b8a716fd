study: unicycle-readings
description: >
  The two readings of the unicycle reference (29) (erratum 7, docs/derivation.md section
  9), co-simulated with the paper's settings (h = 0.01, Q = 1e4 I3, R = 1e-7 I2,
  v_ref = 15 m/s, w_ref = 4 rad/s, d = 0.5 m, start at (0, 4 m, -pi)). Literal (29):
  the reference moves with G_bar (no d terms) and a residual of about 0.26 m remains;
  offset reading: the reference is the off-axis point (distance d) of a reference
  unicycle, Z_ref_dot = G(theta_ref) U_ref, and is tracked with no residual.
system: systems/unicycle.yaml
parameters: {reference.d: 0.5}
design:
  list:
    - {reference.offset_reading: 0}
    - {reference.offset_reading: 1}
metrics:
  e_r_final: {type: steady_state_error, signals: [plant.x, plant.y],
              references: [reference.x_ref, reference.y_ref], tail: 1.0,
              description: "mean position error e_r = ||(x, y) - (x_ref, y_ref)|| over the last 1 s, m"}
  e_r_max_late: {type: max_error, signals: [plant.x, plant.y],
                 references: [reference.x_ref, reference.y_ref], window: [2.0, 1.0e9],
                 description: "max position error e_r for t >= 2 s, m"}
  e_theta_final: {type: steady_state_error, signals: [plant.theta], references: [reference.theta_ref],
                  tail: 1.0, description: "mean |theta - theta_ref| over the last 1 s, rad"}
  v_max: {type: max_control, signals: [controller.v], description: "max |v| over the run, m/s"}
  w_max: {type: max_control, signals: [controller.w], description: "max |w| over the run, rad/s"}
