/* ArmController: state of law (11)/(23) sampled at Ts with the observer (33)-(34). */
#ifndef ARM_CONTROLLER_H
#define ARM_CONTROLLER_H

#include "npc_core.h"

typedef struct {
    npc_arm_sampler ctl; /* x_hat, e0, e, y_prev, tau_prev of controllers.ArmController */
    long k_next;         /* index of the next sample t_k = t_start + k Ts */
    /* derived from the parameters by model_configure */
    double alpha[4][4];  /* alpha_0..alpha_3 of (11)/(23), row-major 2x2 */
    double R[4];
    npc_arm_model model; /* the nominal model the law knows */
    npc_observer observer;
    npc_saturation saturation;
} ModelState;

#endif
