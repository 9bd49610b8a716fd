# Issue 14: the paper's arm loop (systems/arm.yaml) run on the same cases with the
# pythonfmu FMUs and with their native C twins (`fmus` group: the system file's `fmus`
# key per run). The metrics of each pair of rows are equal to the digits printed;
# tests/fmi/test_native.py bounds the signals themselves (max |dq| <= 1e-9 rad).
# Build:  python build_fmu.py && python build_fmu.py --native
# Run:    taylor-npc run studies/native/arm-twins.yaml --out results/native-twins
# Report: taylor-npc report results/native-twins
study: native-arm-twins
description: >
  The arm loop of Section 3.2 with the Python FMUs and with the native C twins, on the
  paper's cases: observer on and off, law (11) and (23), nominal and the paper's mismatch
  with friction.
system: ../systems/arm.yaml
parameters: {experiment.stop: 3.0}
design:
  product:
    - list:
        - {mismatch: nominal, controller.observer: 1, controller.integral: 0}
        - {mismatch: nominal, controller.observer: 0, controller.integral: 0}
        - {mismatch: paper, controller.observer: 1, controller.integral: 0}
        - {mismatch: paper, controller.observer: 1, controller.integral: 1}
    - grid: {fmus: [python, native]}
metrics:
  e_rms: {type: rms_error, signals: [plant.q1, plant.q2], references: [reference.q_ref1, reference.q_ref2],
          description: "RMS joint position error, rad"}
  e_max_after_1s: {type: max_error, signals: [plant.q1, plant.q2],
                   references: [reference.q_ref1, reference.q_ref2], window: [1.0, 1.0e9],
                   description: "max joint position error after 1 s, rad"}
  tau_max: {type: max_control, signals: [controller.tau1, controller.tau2],
            description: "max |tau|, N m"}
  obs_err: {type: observer_error, signals: [plant.q1, plant.q2, plant.q_dot1, plant.q_dot2],
            estimates: [controller.q_hat1, controller.q_hat2, controller.q_dot_hat1, controller.q_dot_hat2],
            window: [0.2, 1.0e9], description: "max observer error after 0.2 s"}
