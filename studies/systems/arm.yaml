# The paper's arm closed loop (Section 3.2): prefiltered step, predictive law with the
# Gauthier observer, two-link arm. Start values are the paper's (and the core presets');
# the parameters below are those of the tight-tracking preset `arm-nominal-tight`
# (docs/derivation.md, erratum 6). Studies override any of them.
system: arm
description: Two-link arm, reference -> ArmController (law (11)/(23), observer) -> TwoLinkArm
fmu_dir: ../../build/fmus
experiment: {start: 0.0, stop: 3.0, step: 0.001}
components:
  reference:
    fmu: ArmReference.fmu
  controller:
    fmu: ArmController.fmu
    parameters: {R_11: 1.0e-12, R_22: 1.0e-12, observer: true, integral: false}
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
