study: unicycle
description: >
  The paper's unicycle scenario (Section 3.1, Figs. 1-3), co-simulated: h = 0.01,
  Q = 1e4 I3, R = 1e-7 I2, v_ref = 15 m/s, w_ref = 4 rad/s, d = 0.5 m, start at
  (0, 4 m, -pi). The reference's initial pose is not printed (erratum 7): the system
  starts it at the origin heading along x.
system: systems/unicycle.yaml
design:
  list:
    - {}
metrics:
  e_r_rms: {type: rms_error, signals: [plant.x, plant.y], references: [reference.x_ref, reference.y_ref],
            description: "RMS position error, m"}
  e_r_final: {type: steady_state_error, signals: [plant.x, plant.y],
              references: [reference.x_ref, reference.y_ref], tail: 0.5,
              description: "mean position error over the last 0.5 s, m"}
  settling: {type: settling_time, signals: [plant.x, plant.y],
             references: [reference.x_ref, reference.y_ref], tolerance: 0.5,
             description: "time after which the position error stays below 0.5 m, s"}
  v_max: {type: max_control, signals: [controller.v], description: "max |v|, m/s"}
  w_max: {type: max_control, signals: [controller.w], description: "max |w|, rad/s"}
