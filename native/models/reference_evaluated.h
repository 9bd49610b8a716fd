/* A reference evaluated at the communication point, shared by ArmReference and
 * UnicycleReference (their adapters' initial_outputs and advance): the outputs at the
 * start time after initialisation, at t + dt after each step; no inputs, so nothing to
 * refresh. Included by a model file that defines
 *     static void evaluate(npc_instance *, double t);   the outputs at time t */
#ifndef REFERENCE_EVALUATED_H
#define REFERENCE_EVALUATED_H

void model_initial_outputs(npc_instance *c) { evaluate(c, c->x.start_time); }

int model_refresh_outputs(npc_instance *c)
{
    (void)c;
    return 0;
}

int model_advance(npc_instance *c, double t, double dt)
{
    evaluate(c, t + dt);
    return 0;
}

#endif /* REFERENCE_EVALUATED_H */
