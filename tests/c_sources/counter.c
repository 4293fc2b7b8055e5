/* Counter (FMI 2.0): n counts up by step_by at each doStep while enable is true, from the parameter first.
 * odd says whether n is odd, label is "n = <n>". No output depends directly on an input. */
#include "model.h"
#include "fmi2_base.h"

static const char *model_exit_init(Instance *m) {
    m->i[VR_n] = m->i[VR_first];
    return NULL;
}

static void model_calculate(Instance *m) {
    char text[64];
    m->b[VR_odd] = m->i[VR_n] % 2 != 0;
    snprintf(text, sizeof text, "n = %d", m->i[VR_n]);
    set_string(&m->s[VR_label], text);
}

static const char *model_step(Instance *m, double t, double h) {
    (void)t, (void)h;
    if (m->b[VR_enable]) m->i[VR_n] += m->i[VR_step_by];
    return NULL;
}

static const char *model_terminate(Instance *m) {
    (void)m;
    return NULL;
}
