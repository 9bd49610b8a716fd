/* Unicycle: the plant state between communication points (plant.PlantIntegrator). */
#ifndef UNICYCLE_H
#define UNICYCLE_H

#include "npc_core.h"

typedef struct {
    int have_plant;
    double t, x[3], h_hint;
    long n_steps;
} ModelState;

#endif
