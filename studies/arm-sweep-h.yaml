study: arm-sweep-h
description: >
  Prediction horizon h from 5 ms to 50 ms, tight weights, nominal arm with observer,
  co-simulated. The error poles scale like 1/h (Section 2.1).
system: systems/arm.yaml
design:
  grid: {controller.h: {start: 0.005, stop: 0.05, num: 10}}
metrics:
  e_rms: {type: rms_error, signals: [plant.q1, plant.q2], references: [reference.q_ref1, reference.q_ref2]}
  e_max_after_1s: {type: max_error, signals: [plant.q1, plant.q2],
                   references: [reference.q_ref1, reference.q_ref2], window: [1.0, 1.0e9]}
  tau_max: {type: max_control, signals: [controller.tau1, controller.tau2], window: [0.1, 1.0e9]}
