study: arm-sweep-theta
description: >
  Observer gain theta from 5 to 500 1/s (not given in the paper), tight weights,
  co-simulated. A faster observer converges sooner and raises the initial torque peak.
system: systems/arm.yaml
design:
  grid: {controller.theta: {start: 5, stop: 500, num: 9, scale: log}}
metrics:
  obs_err: {type: observer_error, signals: [plant.q1, plant.q2, plant.q_dot1, plant.q_dot2],
            estimates: [controller.q_hat1, controller.q_hat2, controller.q_dot_hat1, controller.q_dot_hat2],
            window: [0.5, 1.0e9]}
  e_rms: {type: rms_error, signals: [plant.q1, plant.q2], references: [reference.q_ref1, reference.q_ref2]}
  tau_max: {type: max_control, signals: [controller.tau1, controller.tau2]}
