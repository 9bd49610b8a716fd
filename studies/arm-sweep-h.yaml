study: arm-sweep-h
description: >
  Prediction horizon h from 5 ms to 50 ms, tight weights, nominal arm with observer.
  Error poles scale like 1/h (Section 2.1), so tracking degrades as h grows.
system: {backend: core, preset: arm-nominal-tight}
design:
  grid: {h: {start: 0.005, stop: 0.05, num: 10}}
metrics:
  e_rms: {type: rms_error, signals: [plant.q1, plant.q2], references: [reference.q1_ref, reference.q2_ref]}
  e_max_after_1s: {type: max_error, signals: [plant.q1, plant.q2],
                   references: [reference.q1_ref, reference.q2_ref], window: [1.0, 1.0e9]}
  tau_max: {type: max_control, signals: [controller.tau1, controller.tau2], window: [0.1, 1.0e9]}
