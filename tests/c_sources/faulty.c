/* Faulty (FMI 2.0): y = u, steps counts the steps; it fails where its parameters say: exitInitializationMode
 * (fail_init), the doStep from step fail_at_step on (counted from 0; -1: none), terminate (fail_terminate). */
#include "model.h"
#include "fmi2_base.h"

static const char *model_exit_init(Instance *m) {
    return m->b[VR_fail_init] ? "refusing to initialise: fail_init is true" : NULL;
}

static void model_calculate(Instance *m) {
    m->r[VR_y] = m->r[VR_u];
    m->i[VR_steps] = m->steps;
}

static const char *model_step(Instance *m, double t, double h) {
    (void)t, (void)h;
    static char why[128];
    if (m->i[VR_fail_at_step] < 0 || m->steps < m->i[VR_fail_at_step]) return NULL;
    snprintf(why, sizeof why, "step %d refused: fail_at_step is %d", m->steps, m->i[VR_fail_at_step]);
    return why;
}

static const char *model_terminate(Instance *m) {
    return m->b[VR_fail_terminate] ? "refusing to terminate: fail_terminate is true" : NULL;
}
