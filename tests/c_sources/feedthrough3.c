/* Feedthrough3 (FMI 3.0): an input and an output of every type, each output from its input at once:
 * a float 2 x + 1, an integer x + 1 (wrapping around at its width), a Boolean its negation, a String
 * "<" s ">", a Binary its bytes in reverse order. fail_init makes exitInitializationMode fail. */
#include "model.h"
#include "fmi3_base.h"

static const char *model_exit_init(Instance *m) {
    return m->b[VR_fail_init] ? "refusing to initialise: fail_init is true" : NULL;
}

static void model_calculate(Instance *m) {
    char text[512];
    m->d[VR_f64_out] = 2.0 * m->d[VR_f64_in] + 1.0;
    m->f[VR_f32_out] = 2.0f * m->f[VR_f32_in] + 1.0f;
    m->i8[VR_i8_out] = (fmi3Int8)(m->i8[VR_i8_in] + 1);
    m->u8[VR_u8_out] = (fmi3UInt8)(m->u8[VR_u8_in] + 1);
    m->i16[VR_i16_out] = (fmi3Int16)(m->i16[VR_i16_in] + 1);
    m->u16[VR_u16_out] = (fmi3UInt16)(m->u16[VR_u16_in] + 1);
    m->i32[VR_i32_out] = m->i32[VR_i32_in] + 1;
    m->u32[VR_u32_out] = m->u32[VR_u32_in] + 1u;
    m->i64[VR_i64_out] = m->i64[VR_i64_in] + 1;
    m->u64[VR_u64_out] = m->u64[VR_u64_in] + 1u;
    m->b[VR_b_out] = !m->b[VR_b_in];
    snprintf(text, sizeof text, "<%s>", m->s[VR_s_in] ? m->s[VR_s_in] : "");
    set_string(&m->s[VR_s_out], text);
    size_t n = m->xn[VR_x_in];
    fmi3Byte reversed[256];
    for (size_t k = 0; k < n && k < sizeof reversed; k++) reversed[k] = m->x[VR_x_in][n - 1 - k];
    set_binary(m, VR_x_out, reversed, n < sizeof reversed ? n : sizeof reversed);
}

static const char *model_step(Instance *m, double t, double h) {
    (void)m, (void)t, (void)h;
    return NULL;
}

static const char *model_terminate(Instance *m) {
    (void)m;
    return NULL;
}
