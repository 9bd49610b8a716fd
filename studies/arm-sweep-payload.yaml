study: arm-sweep-payload
description: >
  Payload mass Delta m2 from 0 to 10 kg on link 2 (no other mismatch), tight weights,
  without and with integral action, 10 s, co-simulated.
system: systems/arm.yaml
parameters: {experiment.stop: 10.0}
design:
  product:
    - grid: {plant.delta_m2: {start: 0, stop: 10, num: 6}}
    - grid: {controller.integral: [0, 1]}
metrics:
  e_rms: {type: rms_error, signals: [plant.q1, plant.q2], references: [reference.q_ref1, reference.q_ref2]}
  e_ss: {type: steady_state_error, signals: [plant.q1, plant.q2],
         references: [reference.q_ref1, reference.q_ref2], tail: 2.0}
  tau_max: {type: max_control, signals: [controller.tau1, controller.tau2], window: [0.1, 1.0e9]}
