study: arm-integral-coefficients
description: >
  Erratum 1: the exact Q0 coefficients of (23) (the minimiser of cost (22)) against the
  ones printed in the paper (twice the exact alpha_0..alpha_2, four times alpha_3), under
  the paper's mismatch with integral action (Q0 = 1e4 I2) and tight R, 20 s, co-simulated.
system: systems/arm.yaml
parameters: {experiment.stop: 20.0, mismatch: paper, controller.integral: 1}
design:
  grid: {controller.printed_alpha: [0, 1]}
metrics:
  e2_ss: {type: steady_state_error, signals: [plant.q2], references: [reference.q_ref2], tail: 2.0,
          description: "mean |q2 - q2_ref| over the last 2 s, rad"}
  e_rms: {type: rms_error, signals: [plant.q1, plant.q2], references: [reference.q_ref1, reference.q_ref2],
          description: "RMS joint position error, rad"}
  settling: {type: settling_time, signals: [plant.q2], references: [reference.q_ref2], tolerance: 0.005,
             description: "time after which |q2 - q2_ref| stays below 5 mrad, s"}
