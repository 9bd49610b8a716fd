# Issue 20 (c), with unicycle-offset.yaml the other reading of the
# reference (erratum 7). A tuning study (docs/studies.md, "Tuning"); not run by make demo:
#   taylor-npc run studies/tuning/unicycle-literal.yaml --out results/tuning/unicycle-literal
study: tune-unicycle-literal
description: >
  The unicycle (Section 3.1, v_ref = 15 m/s, w_ref = 4 rad/s, d = 0.5 m, start at
  (0, 4 m, -pi), 3 s, co-simulated) under the literal reading of (29): the reference moves with G_bar, and with the paper's weights a residual of about 0.26 m remains (derivation section 9). Which position weight Q_11 = Q_22,
  heading weight Q_33 and R = R_11 = R_22 leave the smallest position error over the
  last second, with the start-up turn rate |w| within 700 rad/s (the paper's weights
  give 620)? The paper's weights (Q = 1e4 I3, R = 1e-7 I2) are the first trial.
system: ../systems/unicycle.yaml
parameters: {reference.d: 0.5, reference.offset_reading: 0}
design:
  optimize:
    parameters:
      Q_pos: {sets: [controller.Q_11, controller.Q_22], low: 1.0e2, high: 1.0e6, scale: log}
      controller.Q_33: {low: 1.0, high: 1.0e6, scale: log}
      R: {sets: [controller.R_11, controller.R_22], low: 1.0e-9, high: 1.0e-5, scale: log}
    objectives: {e_r_final: minimize}
    constraints: ["w_max <= 700"]
    sampler: tpe
    trials: 30
    batch: 4
    seed: 0
    baselines:
      paper: {Q_pos: 1.0e4, controller.Q_33: 1.0e4, R: 1.0e-7}
metrics:
  e_r_final: {type: steady_state_error, signals: [plant.x, plant.y],
              references: [reference.x_ref, reference.y_ref], tail: 1.0,
              description: "mean position error e_r = ||(x, y) - (x_ref, y_ref)|| over the last 1 s, m"}
  e_theta_final: {type: steady_state_error, signals: [plant.theta], references: [reference.theta_ref],
                  tail: 1.0, description: "mean |theta - theta_ref| over the last 1 s, rad"}
  v_max: {type: max_control, signals: [controller.v], description: "max |v| over the run, m/s"}
  w_max: {type: max_control, signals: [controller.w], description: "max |w| over the run, rad/s"}
