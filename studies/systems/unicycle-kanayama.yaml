# Peer of unicycle.yaml (issue 7): the same loop with Kanayama's law in place of law (30).
system: unicycle-kanayama
description: Unicycle, reference circle -> KanayamaController -> Unicycle
fmu_dir: ../../build/fmus
experiment: {start: 0.0, stop: 3.0, step: 0.001}
components:
  reference:
    fmu: UnicycleReference.fmu
  controller:
    fmu: KanayamaController.fmu
  plant:
    fmu: Unicycle.fmu
connections:
  - plant.x -> controller.x
  - plant.y -> controller.y
  - plant.theta -> controller.theta
  - reference.x_ref -> controller.x_ref
  - reference.y_ref -> controller.y_ref
  - reference.theta_ref -> controller.theta_ref
  - reference.x_dot_ref -> controller.x_dot_ref
  - reference.y_dot_ref -> controller.y_dot_ref
  - reference.theta_dot_ref -> controller.theta_dot_ref
  - controller.v -> plant.v
  - controller.w -> plant.w
record: [controller.e_x, controller.e_y, controller.e_theta]
