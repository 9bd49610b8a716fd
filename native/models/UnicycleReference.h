/* UnicycleReference: no state; the circle (29) is evaluated in closed form. */
#ifndef UNICYCLE_REFERENCE_H
#define UNICYCLE_REFERENCE_H

typedef struct {
    int unused; /* C99 has no empty struct */
} ModelState;

#endif
