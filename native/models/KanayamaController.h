/* KanayamaController: the sample counter and the saturation. */
#ifndef KANAYAMA_CONTROLLER_H
#define KANAYAMA_CONTROLLER_H

#include "npc_core.h"

typedef struct {
    long k_next;
    npc_saturation saturation;
} ModelState;

#endif
