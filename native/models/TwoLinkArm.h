/* TwoLinkArm: the plant state between communication points (plant.PlantIntegrator). */
#ifndef TWO_LINK_ARM_H
#define TWO_LINK_ARM_H

#include "npc_core.h"

typedef struct {
    int have_plant;     /* a plant was built: re-configuring keeps its state */
    double t, x[4], h_hint;
    long n_steps;
    npc_arm_model model; /* the plant with mismatch and friction */
} ModelState;

#endif
