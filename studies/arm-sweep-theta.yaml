study: arm-sweep-theta
description: >
  Observer gain theta from 5 to 500 1/s (not given in the paper), tight weights. A faster
  observer converges sooner and raises the initial torque peak.
system: {backend: core, preset: arm-nominal-tight}
design:
  grid: {theta: {start: 5, stop: 500, num: 9, scale: log}}
metrics:
  obs_err: {type: observer_error, signals: [plant.q1, plant.q2, plant.q1_dot, plant.q2_dot],
            estimates: [controller.q1_hat, controller.q2_hat, controller.q1_dot_hat, controller.q2_dot_hat],
            window: [0.5, 1.0e9]}
  e_rms: {type: rms_error, signals: [plant.q1, plant.q2], references: [reference.q1_ref, reference.q2_ref]}
  tau_max: {type: max_control, signals: [controller.tau1, controller.tau2]}
