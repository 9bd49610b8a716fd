/* ArmReference: the set-point generator and prefilter system, propagated exactly. */
#ifndef ARM_REFERENCE_H
#define ARM_REFERENCE_H

#include "npc_core.h"

#define ARM_REFERENCE_CACHE 4

typedef struct {
    double A[64], X0[8]; /* X' = A X, X = [1, t, e^-at, t e^-at, q1, q1_dot, q2, q2_dot] */
    double c[4];         /* r = c . basis */
    double t, X[8];      /* ArmReferenceEvaluator: the time and state last evaluated */
    double dt[ARM_REFERENCE_CACHE], phi[ARM_REFERENCE_CACHE][64]; /* expm(A dt) by dt */
    int n_cached, next_slot;
} ModelState;

#endif
