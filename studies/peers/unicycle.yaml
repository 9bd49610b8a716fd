# Issue 7: the unicycle (Section 3.1): law (30) against Kanayama's law, as printed and
# with speed limits (erratum 7). Kanayama treats the measured point as the axle centre
# (d = 0; see taylor_npc.peers.kanayama for the off-axis caveat).
# Run: taylor-npc run studies/peers/unicycle.yaml --out results/peers-unicycle
study: peers-unicycle
description: Law (30) against Kanayama's tracking law
system: {backend: python, callable: "taylor_npc.studies.peer_backend:system",
         options: {preset: unicycle}}
design:
  product:
    - list:
        - {controller.v_max: 0.0, controller.w_max: 0.0}   # 0: no limit
        - {controller.v_max: 30.0, controller.w_max: 20.0}
    - grid: {controller: [npc, kanayama]}
metrics:
  e_rms: {type: rms_error, signals: [plant.x, plant.y], references: [reference.x_ref, reference.y_ref]}
  e_max_settled: {type: max_error, signals: [plant.x, plant.y],
                  references: [reference.x_ref, reference.y_ref], window: [0.5, 3.0]}
  u_max_abs: {type: max_control, signals: [controller.v, controller.w]}
