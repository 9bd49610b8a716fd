# Issue 7: integral action under the paper's mismatch (Section 3.2): law (23) against
# computed torque with the Ki of (23) (NMPC has no integral action).
# Run: taylor-npc run studies/peers/arm-integral.yaml --out results/peers-arm-integral
study: peers-arm-integral
description: Law (23) against PID computed torque under mismatch, with the observer
system: {backend: python, callable: "taylor_npc.studies.peer_backend:system",
         options: {preset: arm-integral-tight}}
design:
  grid: {controller: [npc, computed_torque]}
metrics:
  e_rms: {type: rms_error, signals: [plant.q1, plant.q2],
          references: [reference.q_ref1, reference.q_ref2]}
  e_max_settled: {type: max_error, signals: [plant.q1, plant.q2],
                  references: [reference.q_ref1, reference.q_ref2], window: [0.5, 20.0]}
  e_steady: {type: steady_state_error, signals: [plant.q1, plant.q2],
             references: [reference.q_ref1, reference.q_ref2], tail: 2.0}
  tau_max_abs: {type: max_control, signals: [controller.tau1, controller.tau2]}
