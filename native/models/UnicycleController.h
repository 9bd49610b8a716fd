/* UnicycleController: the gains of law (30) and the sample counter. */
#ifndef UNICYCLE_CONTROLLER_H
#define UNICYCLE_CONTROLLER_H

#include "npc_core.h"

typedef struct {
    long k_next;
    double K[9], Gamma[9], V1[9], R[4]; /* law (7) gains for r = (1, 1, 1) */
    npc_saturation saturation;
} ModelState;

#endif
