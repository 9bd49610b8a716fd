study: arm-sweep-R
description: >
  Control weight R from 1e-14 to 1e-6 (times I2), printed Q1 = Q2 = 2e2 I2, h = 0.01,
  co-simulated. Erratum 6: tracking is tight only while R ||M||^2 << h^5 (Q1 + 4 Q2)/20
  = 5e-9, i.e. R well below about 2e-11; the printed R = 1e-8 is on the weak side.
system: systems/arm.yaml
design:
  zip:
    controller.R_11: &R {start: 1.0e-14, stop: 1.0e-6, num: 9, scale: log}
    controller.R_22: *R
metrics:
  e_rms: {type: rms_error, signals: [plant.q1, plant.q2], references: [reference.q_ref1, reference.q_ref2]}
  e_ss: {type: steady_state_error, signals: [plant.q1, plant.q2],
         references: [reference.q_ref1, reference.q_ref2], tail: 0.5}
  tau_max: {type: max_control, signals: [controller.tau1, controller.tau2], window: [0.1, 1.0e9]}
