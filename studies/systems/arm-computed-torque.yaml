# Peer of arm.yaml (issue 7): the same loop with computed torque in place of law (11);
# same reference, Gauthier observer and plant. Gains: the limit R = 0, Q2 -> 0 of law (11)
# at h = 0.01 s (Kp = 10/(3 h^2), Kd = 5/(2 h)), the FMU start values.
system: arm-computed-torque
description: Two-link arm, reference -> ComputedTorqueController (observer) -> TwoLinkArm
fmu_dir: ../../build/fmus
experiment: {start: 0.0, stop: 3.0, step: 0.001}
components:
  reference:
    fmu: ArmReference.fmu
  controller:
    fmu: ComputedTorqueController.fmu
    parameters: {observer: true, integral: false}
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
