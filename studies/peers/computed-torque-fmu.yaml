# Issue 7: computed torque co-simulated from its FMU (ComputedTorqueController.fmu in
# systems/arm-computed-torque.yaml), on the cases of studies/peers/arm.yaml that apply to it
# (it has no R). Parameter and signal names are the FMUs', as in every cosim study, so
# the rows compare one to one with studies/peers/arm.yaml's computed_torque rows (core backend).
# Run: taylor-npc run studies/peers/computed-torque-fmu.yaml --out results/peers-ct-fmu
study: peers-computed-torque-fmu
description: Computed torque (gains matched to law (11)) through the co-simulation master
system: ../systems/arm-computed-torque.yaml
parameters: {experiment.stop: 3.0}
design:
  list:
    - {mismatch: nominal, controller.observer: 1}
    - {mismatch: nominal, controller.observer: 0}
    - {mismatch: nominal, controller.observer: 1, controller.tau_max1: 1000.0,
       controller.tau_max2: 1000.0}
    - {mismatch: paper, controller.observer: 1}
metrics:
  e_rms: {type: rms_error, signals: [plant.q1, plant.q2],
          references: [reference.q_ref1, reference.q_ref2]}
  e_max_settled: {type: max_error, signals: [plant.q1, plant.q2],
                  references: [reference.q_ref1, reference.q_ref2], window: [0.5, 3.0]}
  tau_max_abs: {type: max_control, signals: [controller.tau1, controller.tau2]}
