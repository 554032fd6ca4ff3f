/*
 * wfw_q.c: coefficient construction, 1 - exp(-x), and CORDIC sin/cos/atan2 (integers only).
 * See wfw_q.h. The CORDIC tables are in generated/wfw_constants.h (tools/gen_constants.py).
 */
#include "wfw_q.h"
#include "wfw_constants.h"

#define WQ_TWO30 ((int64_t)1073741824L)

static const int32_t cordic_atan_q30[WFW_CORDIC_N] = WFW_CORDIC_ATAN_Q30;

static uint64_t u_abs64(int64_t v)
{
    return v < 0 ? (uint64_t)0 - (uint64_t)v : (uint64_t)v;
}

wq_coef wq_from_q(int64_t v, int q)
{
    wq_coef c;
    uint64_t a = u_abs64(v);
    int shift = 0;
    if (v == 0) {
        c.m = 0;
        c.q = 30;
        return c;
    }
    while ((a >> shift) >= (uint64_t)WQ_TWO30) {
        shift++;
    }
    if (shift > 0) {
        int64_t m = q_shr_round(v, shift);
        c.m = (int32_t)m; /* |m| <= 2^30 after rounding: fits */
        c.q = (int_least16_t)(q - shift);
        return c;
    }
    /* Exact up-normalisation: more significant bits for later products. */
    while (a < (uint64_t)(WQ_TWO30 / 2) && q < 120) {
        a *= 2u;
        v *= 2;
        q++;
    }
    c.m = (int32_t)v;
    c.q = (int_least16_t)q;
    return c;
}

wq_coef wq_ratio(int64_t num, int64_t den)
{
    uint64_t n = u_abs64(num);
    uint64_t d = u_abs64(den);
    int neg = (num < 0) != (den < 0);
    uint64_t ip, rem, m;
    int q = 0;
    wq_coef c;
    if (d == 0u || n == 0u) {
        c.m = 0;
        c.q = 30;
        return c;
    }
    ip = n / d;
    rem = n % d;
    if (ip >= (uint64_t)WQ_TWO30) {
        /* Large ratio: integer part only (its rounding error is < 2^-30 relative). */
        int64_t r = (int64_t)(ip + ((2u * rem >= d) ? 1u : 0u));
        return wq_from_q(neg ? -r : r, 0);
    }
    m = ip;
    /* One quotient bit per step (d < 2^62 here, so 2 rem cannot overflow). */
    while (m < (uint64_t)(WQ_TWO30 / 2) && q < 120) {
        rem *= 2u;
        m *= 2u;
        if (rem >= d) {
            rem -= d;
            m += 1u;
        }
        q++;
    }
    if (2u * rem >= d) {
        m += 1u;
    }
    c.m = neg ? -(int32_t)m : (int32_t)m;
    c.q = (int_least16_t)q;
    return c;
}

wq_coef wq_mul(wq_coef a, wq_coef b)
{
    return wq_from_q((int64_t)a.m * (int64_t)b.m, (int)a.q + (int)b.q);
}

wq_coef wq_neg(wq_coef a)
{
    a.m = -a.m; /* |m| < 2^31: no overflow */
    return a;
}

int32_t wq_to_q(wq_coef c, int outq)
{
    return q_sat32(q_shr_round(c.m, (int)c.q - outq));
}

/* round(a * b / 2^56) for a, b <= 2^58, by 32-bit limbs (no 128-bit type in C99). */
static uint64_t mul_q56(uint64_t a, uint64_t b)
{
    const uint64_t lo32 = 0xFFFFFFFFu;
    uint64_t a0 = a & lo32, a1 = a >> 32, b0 = b & lo32, b1 = b >> 32;
    uint64_t lo = a0 * b0;
    uint64_t mid = a1 * b0 + a0 * b1; /* < 2^59 for a, b <= 2^58 */
    uint64_t hi = a1 * b1;
    uint64_t t = lo + ((mid & lo32) << 32);
    uint64_t carry = (t < lo) ? 1u : 0u;
    uint64_t r;
    hi += (mid >> 32) + carry;
    /* + 2^55 for rounding */
    lo = t + ((uint64_t)1 << 55);
    if (lo < t) {
        hi += 1u;
    }
    r = (hi << 8) | (lo >> 56);
    return r;
}

wq_coef wq_one_minus_exp_neg(wq_coef x)
{
    const uint64_t one = (uint64_t)1 << 56;
    uint64_t y, t, k;
    int n = 0;
    int64_t yq;
    wq_coef c;
    if (x.m <= 0) {
        c.m = 0;
        c.q = 30;
        return c;
    }
    yq = q_shr_round(x.m, (int)x.q - 56); /* Q56; saturates at 2^62 = 64 */
    if (yq > (int64_t)40 * (int64_t)one) {
        return wq_from_q(1, 0); /* exp(-40) < 5e-18 */
    }
    y = (uint64_t)yq;
    while (y > ((uint64_t)1 << 50)) { /* reduce to y <= 1/64 */
        y = (y + 1u) >> 1;
        n++;
    }
    /* 1 - e^-y = y (1 - y/2 (1 - y/3 (1 - y/4 (1 - y/5 (1 - y/6 (1 - y/7)))))) */
    t = one - y / 7u;
    t = one - mul_q56(y, t) / 6u;
    t = one - mul_q56(y, t) / 5u;
    t = one - mul_q56(y, t) / 4u;
    t = one - mul_q56(y, t) / 3u;
    t = one - mul_q56(y, t) / 2u;
    k = mul_q56(y, t);
    while (n-- > 0) { /* 1 - e^-2y = 2k - k^2 */
        k = 2u * k - mul_q56(k, k);
    }
    return wq_from_q((int64_t)k, 56);
}

/* Angle constants in Q30 (int64) derived from 2 pi in Q60. */
#define WQ_TWO_PI_Q30 (q_shr_round(WFW_TWO_PI_Q60, 30))
#define WQ_PI_Q30 (q_shr_round(WFW_TWO_PI_Q60, 31))
#define WQ_HALF_PI_Q30 (q_shr_round(WFW_TWO_PI_Q60, 32))

void wq_sincos(int32_t theta_q24, int32_t *sin_q30, int32_t *cos_q30)
{
    int64_t t = (int64_t)theta_q24 * 64; /* Q30: reduce without rounding pi to Q24 */
    int64_t x, y, z;
    int neg = 0;
    int i;
    while (t > WQ_PI_Q30) {
        t -= WQ_TWO_PI_Q30;
    }
    while (t < -WQ_PI_Q30) {
        t += WQ_TWO_PI_Q30;
    }
    if (t > WQ_HALF_PI_Q30) {
        t -= WQ_PI_Q30;
        neg = 1;
    } else if (t < -WQ_HALF_PI_Q30) {
        t += WQ_PI_Q30;
        neg = 1;
    }
    z = t;
    x = (int64_t)WFW_CORDIC_INV_GAIN_Q30 * WQ_TWO30; /* Q60 */
    y = 0;
    for (i = 0; i < WFW_CORDIC_N; i++) {
        int64_t dx = q_asr(y, i), dy = q_asr(x, i);
        if (z >= 0) {
            x -= dx;
            y += dy;
            z -= cordic_atan_q30[i];
        } else {
            x += dx;
            y -= dy;
            z += cordic_atan_q30[i];
        }
    }
    x = q_shr_round(x, 30);
    y = q_shr_round(y, 30);
    if (neg) {
        x = -x;
        y = -y;
    }
    *cos_q30 = q_sat32(x);
    *sin_q30 = q_sat32(y);
}

int32_t wq_atan2(int32_t yi, int32_t xi)
{
    int64_t x = xi, y = yi, z = 0, t;
    uint64_t mag;
    int i;
    if (xi == 0 && yi == 0) {
        return 0;
    }
    mag = u_abs64(x) > u_abs64(y) ? u_abs64(x) : u_abs64(y);
    while (mag < ((uint64_t)1 << 59)) { /* normalise to 2^59..2^60: CORDIC growth stays < 2^62 */
        mag *= 2u;
        x *= 2;
        y *= 2;
    }
    if (x < 0) {
        if (y >= 0) { /* rotate by -90 deg */
            t = x;
            x = y;
            y = -t;
            z = WFW_HALF_PI_Q30;
        } else { /* rotate by +90 deg */
            t = x;
            x = -y;
            y = t;
            z = -(int64_t)WFW_HALF_PI_Q30;
        }
    }
    for (i = 0; i < WFW_CORDIC_N; i++) {
        int64_t dx = q_asr(y, i), dy = q_asr(x, i);
        if (y > 0) {
            x += dx;
            y -= dy;
            z += cordic_atan_q30[i];
        } else {
            x -= dx;
            y += dy;
            z -= cordic_atan_q30[i];
        }
    }
    return q_sat32(q_shr_round(z, 6));
}
