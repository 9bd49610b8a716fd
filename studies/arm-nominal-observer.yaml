study: arm-nominal-observer
description: >
  The arm without mismatch, observer on (Section 3.2, Figs. 4-7), co-simulated, with
  the printed weights (R = 1e-8 I2, where the M R M term dominates P: erratum 6) and
  with the tight-tracking R = 1e-12 I2.
system: systems/arm.yaml
design:
  zip:
    controller.R_11: &R [1.0e-8, 1.0e-12]
    controller.R_22: *R
metrics:
  e_rms: {type: rms_error, signals: [plant.q1, plant.q2], references: [reference.q_ref1, reference.q_ref2],
          description: "RMS joint position error, rad"}
  e_max_after_1s: {type: max_error, signals: [plant.q1, plant.q2],
                   references: [reference.q_ref1, reference.q_ref2], window: [1.0, 1.0e9],
                   description: "max joint position error after 1 s, rad"}
  e_ss: {type: steady_state_error, signals: [plant.q1, plant.q2],
         references: [reference.q_ref1, reference.q_ref2], tail: 0.5,
         description: "mean joint position error over the last 0.5 s, rad"}
  settling: {type: settling_time, signals: [plant.q1, plant.q2],
             references: [reference.q_ref1, reference.q_ref2], tolerance: 0.01,
             description: "time after which the position error stays below 0.01 rad, s"}
  tau_max: {type: max_control, signals: [controller.tau1, controller.tau2],
            description: "max |tau|, N m"}
  tau_max_after_01s: {type: max_control, signals: [controller.tau1, controller.tau2],
                      window: [0.1, 1.0e9], description: "max |tau| after the observer transient, N m"}
  obs_err: {type: observer_error, signals: [plant.q1, plant.q2, plant.q_dot1, plant.q_dot2],
            estimates: [controller.q_hat1, controller.q_hat2, controller.q_dot_hat1, controller.q_dot_hat2],
            window: [0.2, 1.0e9], description: "max observer error after 0.2 s"}
  tracks: {type: met_limits, limits: {e_max_after_1s: {max: 0.01}, tau_max_after_01s: {max: 500}},
           description: "error below 0.01 rad after 1 s with torques below 500 N m after 0.1 s"}
