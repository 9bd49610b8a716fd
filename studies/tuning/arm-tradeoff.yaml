# Issue 20 (b). A tuning study with two objectives (docs/studies.md, "Tuning"); not run
# by `make demo`:  taylor-npc run studies/tuning/arm-tradeoff.yaml --out results/tuning/arm-tradeoff
study: tune-arm-tradeoff
description: >
  The trade-off the R sweep (arm-pareto-R) only circles: tracking error against peak
  torque on the mismatched arm (no integral action, observer on, 3 s, co-simulated),
  over the control weight R and the horizon h together, two objectives, NSGA-II. The
  paper's printed weights (R = 1e-8 I2, h = 0.01) and the tight preset (R = 1e-12 I2)
  are the first trials and are marked on the Pareto front.
system: ../systems/arm.yaml
parameters: {mismatch: paper}
design:
  optimize:
    parameters:
      R: {sets: [controller.R_11, controller.R_22], low: 1.0e-14, high: 1.0e-6, scale: log}
      controller.h: {low: 0.002, high: 0.05, scale: log}
    objectives: {e_rms: minimize, tau_peak: minimize}
    sampler: {name: nsga2, population: 8}
    trials: 48
    batch: 4
    seed: 0
    baselines:
      printed: {R: 1.0e-8, controller.h: 0.01}
      tight: {R: 1.0e-12, controller.h: 0.01}
metrics:
  e_rms: {type: rms_error, signals: [plant.q1, plant.q2], references: [reference.q_ref1, reference.q_ref2],
          window: [0.5, 1.0e9],
          description: "RMS for t >= 0.5 s of the Euclidean norm of (q - q_ref) over both joints, rad"}
  tau_peak: {type: max_control, signals: [controller.tau1, controller.tau2],
             description: "peak |tau| over both joints and the whole run (observer transient included), N m"}
  tau_max: {type: max_control, signals: [controller.tau1, controller.tau2], window: [0.1, 1.0e9],
            description: "peak |tau| over both joints for t >= 0.1 s, N m"}
