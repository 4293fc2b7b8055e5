/* Feedthrough2 (FMI 2.0): each output from its input of the same type, at once (direct feedthrough):
 * r_out = gain r_in + 1, i_out = 3 i_in, b_out = not b_in, s_out = "<" s_in ">". */
#include "model.h"
#include "fmi2_base.h"

static const char *model_exit_init(Instance *m) {
    (void)m;
    return NULL;
}

static void model_calculate(Instance *m) {
    char text[512];
    m->r[VR_r_out] = m->r[VR_gain] * m->r[VR_r_in] + 1.0;
    m->i[VR_i_out] = 3 * m->i[VR_i_in];
    m->b[VR_b_out] = !m->b[VR_b_in];
    snprintf(text, sizeof text, "<%s>", m->s[VR_s_in] ? m->s[VR_s_in] : "");
    set_string(&m->s[VR_s_out], text);
}

static const char *model_step(Instance *m, double t, double h) {
    (void)m, (void)t, (void)h;
    return NULL;
}

static const char *model_terminate(Instance *m) {
    (void)m;
    return NULL;
}
