# Issue 7: the arm's peers on the paper's scenarios (Section 3.2), one study.
# Every run is the preset arm-nominal-tight with the cases below applied; the
# controller is a parameter of the python-backend system taylor_npc.studies.peer_backend.
# Run:    taylor-npc run studies/peers/arm.yaml --out results/peers-arm
# Table:  taylor-npc peers --out results/peers   (same cases, plus compute times)
# NMPC levels need the extra: pip install taylor-npc[peers]
study: peers-arm
description: Law (11)/(23) against computed torque and on-line NMPC (IPOPT, SQP, RTI)
system: {backend: python, callable: "taylor_npc.studies.peer_backend:system",
         options: {preset: arm-nominal-tight}}
parameters: {experiment.stop: 3.0}
design:
  product:
    - list:
        - {mismatch: nominal, controller.observer: 1}
        - {mismatch: nominal, controller.observer: 0}
        - {mismatch: nominal, controller.observer: 1, controller.R_11: 1.0e-8,
           controller.R_22: 1.0e-8}
        - {mismatch: nominal, controller.observer: 1, controller.tau_max1: 1000.0,
           controller.tau_max2: 1000.0}
        - {mismatch: paper, controller.observer: 1}
    - grid: {controller: [npc, computed_torque, nmpc_ipopt, nmpc_sqp, nmpc_rti]}
metrics:
  e_rms: {type: rms_error, signals: [plant.q1, plant.q2],
          references: [reference.q_ref1, reference.q_ref2]}
  e_max_settled: {type: max_error, signals: [plant.q1, plant.q2],
                  references: [reference.q_ref1, reference.q_ref2], window: [0.5, 3.0]}
  tau_max_abs: {type: max_control, signals: [controller.tau1, controller.tau2]}
  step_time_max: {type: max_control, signals: [controller.compute_time]}
