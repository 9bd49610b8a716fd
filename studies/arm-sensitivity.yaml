study: arm-sensitivity
description: >
  How much the modelling choices the paper leaves open move the mismatch results
  (Section 3.2, Fig. 8; tight R = 1e-12 I2, 20 s, co-simulated), one choice at a time
  against the project's base (Coulomb width 0.01 rad/s, Delta l2 moving lc2 by
  Delta l2 / 2, observer with one RK4 step per sample and the line through the last two
  measurements): Coulomb smoothing width 1e-3 rad/s (erratum 4); Delta l2 not entering
  M, C, G at all (Delta l2 = 0) or moving lc2 by the full Delta l2 (plant.delta_l2 = 0.6,
  i.e. lc2 + 0.3) (erratum 5); the observer with 2 RK4 sub-steps and the cubic through
  the last four measurements; measured velocities instead of the observer. Each with and
  without integral action (Q0 = 1e4 I2).
system: systems/arm.yaml
parameters: {experiment.stop: 20.0, mismatch: paper}
design:
  product:
    - grid: {controller.integral: [0, 1]}
    - list:
        - {}
        - {plant.coulomb_width: 1.0e-3}
        - {plant.delta_l2: 0.0}
        - {plant.delta_l2: 0.6}
        - {controller.observer_substeps: 2, controller.observer_cubic: 1}
        - {controller.observer: 0}
metrics:
  e2_ss: {type: steady_state_error, signals: [plant.q2], references: [reference.q_ref2], tail: 2.0,
          description: "mean |q2 - q2_ref| over the last 2 s, rad (joint 2 alone)"}
  e_ss: {type: steady_state_error, signals: [plant.q1, plant.q2],
         references: [reference.q_ref1, reference.q_ref2], tail: 2.0,
         description: "mean Euclidean norm of (q - q_ref) over both joints, last 2 s, rad"}
  e_rms: {type: rms_error, signals: [plant.q1, plant.q2], references: [reference.q_ref1, reference.q_ref2],
          description: "RMS over the run of the Euclidean norm of (q - q_ref), rad"}
  obs_err: {type: observer_error, signals: [plant.q2, plant.q_dot2],
            estimates: [controller.q_hat2, controller.q_dot_hat2], window: [18.0, 20.0],
            description: "max ||(q2, q_dot2) - (q_hat2, q_dot_hat2)|| over the last 2 s (observer bias)"}
  tau_max: {type: max_control, signals: [controller.tau1, controller.tau2], window: [0.1, 1.0e9],
            description: "max |tau| over both joints after 0.1 s, N m"}
