study: arm-integral-convergence
description: >
  Does integral action remove the mismatch offset (Section 2.3, Fig. 8 (b)), given time?
  The paper's mismatch with friction, integral action (Q0 = 1e4 I2), tight R, observer,
  60 s, co-simulated, with the exact alpha_k of (23) and with the printed ones
  (erratum 1). The report fits the decay time constant to the archived error of q2 and
  compares it with the linearised loop (docs/derivation.md section 7).
system: systems/arm.yaml
parameters: {experiment.stop: 60.0, mismatch: paper, controller.integral: 1}
design:
  grid: {controller.printed_alpha: [0, 1]}
metrics:
  t_1mrad: {type: settling_time, signals: [plant.q2], references: [reference.q_ref2], tolerance: 0.001,
            description: "time after which |q2 - q2_ref| stays below 1 mrad, s"}
  e2_final: {type: steady_state_error, signals: [plant.q2], references: [reference.q_ref2], tail: 1.0,
             description: "mean |q2 - q2_ref| over the last 1 s (of 60 s), rad"}
  e2_20s: {type: max_error, signals: [plant.q2], references: [reference.q_ref2], window: [18.0, 20.0],
           description: "max |q2 - q2_ref| for t in [18, 20] s, rad"}
  e_rms: {type: rms_error, signals: [plant.q1, plant.q2], references: [reference.q_ref1, reference.q_ref2],
          description: "RMS joint position error, rad"}
