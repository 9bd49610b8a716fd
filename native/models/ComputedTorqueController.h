/* ComputedTorqueController: state of computed torque sampled at Ts with the observer (33). */
#ifndef COMPUTED_TORQUE_CONTROLLER_H
#define COMPUTED_TORQUE_CONTROLLER_H

#include "npc_core.h"

typedef struct {
    npc_arm_sampler ctl;
    long k_next;
    double Kp[4], Kd[4], Ki[4]; /* row-major 2x2 gains */
    npc_arm_model model;
    npc_observer observer;
    npc_saturation saturation;
} ModelState;

#endif
