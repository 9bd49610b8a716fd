study: arm-mismatch-integral
description: >
  Mismatch (payload Delta m2 = 5 kg, Delta l2 = 0.3 m, Delta I2 = 1/6 kg m^2, friction
  f = f_bar = 10) without and with integral action (Q0 = 1e4 I2), printed and tight R
  (Fig. 8), 20 s, co-simulated.
system: systems/arm.yaml
parameters: {experiment.stop: 20.0}
design:
  product:
    - grid: {mismatch: [nominal, paper]}
    - grid: {controller.integral: [0, 1]}
    - zip:
        controller.R_11: &R [1.0e-8, 1.0e-12]
        controller.R_22: *R
metrics:
  e_rms: {type: rms_error, signals: [plant.q1, plant.q2], references: [reference.q_ref1, reference.q_ref2],
          description: "RMS joint position error, rad"}
  e_ss: {type: steady_state_error, signals: [plant.q1, plant.q2],
         references: [reference.q_ref1, reference.q_ref2], tail: 2.0,
         description: "mean joint position error over the last 2 s, rad"}
  e2_ss: {type: steady_state_error, signals: [plant.q2], references: [reference.q_ref2], tail: 2.0,
          description: "mean |q2 - q2_ref| over the last 2 s, rad"}
  settling: {type: settling_time, signals: [plant.q1, plant.q2],
             references: [reference.q_ref1, reference.q_ref2], tolerance: 0.01,
             description: "time after which the position error stays below 0.01 rad, s"}
  tau_max: {type: max_control, signals: [controller.tau1, controller.tau2], window: [0.1, 1.0e9],
            description: "max |tau| after the observer transient, N m"}
  no_offset: {type: met_limits, limits: {e_ss: {max: 0.001}},
              description: "steady-state error below 1 mrad"}
