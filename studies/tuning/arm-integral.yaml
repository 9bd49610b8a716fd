# Issue 20 (a). A tuning study: Optuna chooses the trials (docs/studies.md, "Tuning").
# Not run by `make demo` (it runs studies/*.yaml only); run it with
#   taylor-npc run studies/tuning/arm-integral.yaml --out results/tuning/arm-integral
#   taylor-npc report results/tuning
study: tune-arm-integral
description: >
  The mismatched arm (the paper's payload and friction, Section 3.2) under law (23)
  with integral action (exact alpha_k) and the observer, 10 s, co-simulated: which R,
  Q0 and observer gain theta leave the smallest position error over the last 2 s while
  the torque stays within 1000 N m once the observer has started (t >= 0.1 s)? The
  paper's printed weights (R = 1e-8 I2, Q0 = 1e4 I2, theta = 50) and the tight preset
  (R = 1e-12 I2) are the first two trials. Q1 = Q2 = 2e2 I2 and h = 0.01 as printed.
system: ../systems/arm.yaml
parameters: {experiment.stop: 10.0, mismatch: paper, controller.integral: 1}
design:
  optimize:
    parameters:
      R: {sets: [controller.R_11, controller.R_22], low: 1.0e-13, high: 1.0e-8, scale: log}
      Q0: {sets: [controller.Q0_11, controller.Q0_22], low: 1.0e2, high: 1.0e7, scale: log}
      controller.theta: {low: 10, high: 200, scale: log}
    objectives: {e_ss: minimize}
    constraints: ["tau_max <= 1000"]
    sampler: tpe
    trials: 40
    batch: 4
    seed: 0
    baselines:
      printed: {R: 1.0e-8, Q0: 1.0e4, controller.theta: 50}
      tight: {R: 1.0e-12, Q0: 1.0e4, controller.theta: 50}
metrics:
  e_ss: {type: steady_state_error, signals: [plant.q1, plant.q2],
         references: [reference.q_ref1, reference.q_ref2], tail: 2.0,
         description: "mean over the last 2 s of the Euclidean norm of (q - q_ref), rad"}
  e2_ss: {type: steady_state_error, signals: [plant.q2], references: [reference.q_ref2], tail: 2.0,
          description: "mean |q2 - q2_ref| over the last 2 s, rad"}
  settling_1mrad: {type: settling_time, signals: [plant.q2], references: [reference.q_ref2],
                   tolerance: 0.001, description: "time after which |q2 - q2_ref| stays below 1 mrad, s"}
  tau_max: {type: max_control, signals: [controller.tau1, controller.tau2], window: [0.1, 1.0e9],
            description: "peak |tau| over both joints for t >= 0.1 s (after the observer's start-up), N m"}
  tau_peak: {type: max_control, signals: [controller.tau1, controller.tau2],
             description: "peak |tau| over the whole run, N m"}
