study: arm-pareto-R
description: >
  The trade-off the paper does not show: tracking error against peak torque as the
  control weight R goes from 1e-14 to 1e-6 (times I2), printed Q1 = Q2 = 2e2 I2,
  h = 0.01, on the nominal and the mismatched arm (no integral action), 3 s,
  co-simulated. The printed R = 1e-8 and the tight preset's R = 1e-12 are marked in the
  Pareto plot. The paper gives no torque limit (it cites Lee and Khalil, 1997, and
  Spong et al., 1992, for "inside the saturation limits").
system: systems/arm.yaml
design:
  product:
    - grid: {mismatch: [nominal, paper]}
    - zip:
        controller.R_11: &R {start: 1.0e-14, stop: 1.0e-6, num: 9, scale: log}
        controller.R_22: *R
metrics:
  e_rms: {type: rms_error, signals: [plant.q1, plant.q2], references: [reference.q_ref1, reference.q_ref2],
          window: [0.5, 1.0e9],
          description: "RMS for t >= 0.5 s of the Euclidean norm of (q - q_ref) over both joints, rad"}
  e_max: {type: max_error, signals: [plant.q1, plant.q2], references: [reference.q_ref1, reference.q_ref2],
          window: [0.5, 1.0e9],
          description: "max for t >= 0.5 s of the Euclidean norm of (q - q_ref), rad"}
  tau_peak: {type: max_control, signals: [controller.tau1, controller.tau2],
             description: "peak |tau| over both joints and the whole run (observer transient included), N m"}
  tau_max: {type: max_control, signals: [controller.tau1, controller.tau2], window: [0.1, 1.0e9],
            description: "peak |tau| over both joints for t >= 0.1 s, N m"}
  obs_err: {type: observer_error, signals: [plant.q1, plant.q2, plant.q_dot1, plant.q_dot2],
            estimates: [controller.q_hat1, controller.q_hat2, controller.q_dot_hat1, controller.q_dot_hat2],
            window: [2.5, 3.0],
            description: "max over t in [2.5, 3] s of ||x - x_hat|| (positions and velocities, both joints)"}
