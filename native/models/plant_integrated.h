/* A plant integrated over each communication step with its inputs held, shared by
 * TwoLinkArm and Unicycle (taylor_npc.control.plant.PlantIntegrator and the adapters
 * plants/TwoLinkArm.py, plants/Unicycle.py): adaptive Dormand-Prince 5(4) from the
 * state at the last communication point, the step-size hint carried over, the state
 * unchanged if the integration fails. Included by a model file that defines
 *     #define PLANT_STATES n
 *     static int rhs(npc_instance *, const void *inputs, const double *x, double *dx);
 *     static void plant_start(npc_instance *, double x0[PLANT_STATES]);  initial state
 *     static void plant_inputs(npc_instance *, double u[2]);              the held inputs
 *     static void plant_write(npc_instance *);                            the outputs
 * and a ModelState with the members have_plant, t, x[PLANT_STATES], h_hint, n_steps. */
#ifndef PLANT_INTEGRATED_H
#define PLANT_INTEGRATED_H

#include <string.h>

static void plant_reset(npc_instance *c)
{
    ModelState *s = STATE(c);
    s->t = 0.0;
    plant_start(c, s->x);
    s->h_hint = 0.0;
    s->n_steps = 0;
}

/* After model_configure's checks: a new plant starts, a re-configured one (a parameter
 * tuned mid-run) keeps its state. */
static int plant_configured(npc_instance *c)
{
    ModelState *s = STATE(c);
    if (!s->have_plant) plant_reset(c);
    s->have_plant = 1;
    return 0;
}

void model_initial_outputs(npc_instance *c)
{
    plant_reset(c);
    plant_write(c);
}

int model_refresh_outputs(npc_instance *c)
{
    (void)c; /* no direct feedthrough */
    return 0;
}

int model_advance(npc_instance *c, double t, double dt)
{
    ModelState *s = STATE(c);
    double u[2], x[PLANT_STATES], h_next;
    long n;
    (void)t;
    plant_inputs(c, u);
    if (npc_dopri5_interval(c, rhs, u, PLANT_STATES, s->t, s->x, s->t + dt, R(c, rtol),
                            R(c, atol), s->h_hint, x, &h_next, &n))
        return 1;
    memcpy(s->x, x, sizeof x);
    s->h_hint = h_next;
    s->t += dt;
    s->n_steps += n;
    plant_write(c);
    return 0;
}

#endif /* PLANT_INTEGRATED_H */
