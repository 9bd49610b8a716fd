# Peer of arm.yaml (issue 7): the same loop with on-line NMPC (NmpcController.fmu, needs
# casadi: pip install taylor-npc[peers]) in place of law (11); same reference, observer,
# plant and weights (the tight preset: R = 1e-12). Default solver: real-time iteration.
system: arm-nmpc
description: Two-link arm, reference -> NmpcController (observer) -> TwoLinkArm
fmu_dir: ../../build/fmus
experiment: {start: 0.0, stop: 3.0, step: 0.001}
components:
  reference:
    fmu: ArmReference.fmu
  controller:
    fmu: NmpcController.fmu
    parameters: {observer: true, ipopt: false}
  plant:
    fmu: TwoLinkArm.fmu
connections:
  - plant.q1 -> controller.q1
  - plant.q2 -> controller.q2
  - plant.q_dot1 -> controller.q_dot1
  - plant.q_dot2 -> controller.q_dot2
  - reference.q_ref1 -> controller.q_ref1
  - reference.q_ref2 -> controller.q_ref2
  - reference.q_dot_ref1 -> controller.q_dot_ref1
  - reference.q_dot_ref2 -> controller.q_dot_ref2
  - reference.q_ddot_ref1 -> controller.q_ddot_ref1
  - reference.q_ddot_ref2 -> controller.q_ddot_ref2
  - controller.tau1 -> plant.tau1
  - controller.tau2 -> plant.tau2
record:
  - controller.q_hat1
  - controller.q_hat2
  - controller.q_dot_hat1
  - controller.q_dot_hat2
  - controller.e0_1
  - controller.e0_2
