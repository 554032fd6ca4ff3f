/*
 * wfw_q.h: IQmath-style fixed-point helpers of the C firmware (C99, integers only).
 *
 * A signal is an int32_t in a Q format fixed per quantity (value = integer / 2^Q; the formats
 * are listed in wfw_controller.h). Products are formed in int64_t and shifted back with
 * rounding to nearest and saturation, like IQmath's _IQNrmpy / _IQNsat. On the TMS320 the
 * 32 x 32 -> 64 multiply is one IMPYL/QMPYL pair; a DSP build would replace q_mul() by
 * _IQNrmpy(a, b) (or __qmpy32 intrinsics) where N is the shift.
 *
 * A *coefficient* (wq_coef) is an int32_t mantissa with its own Q exponent, chosen when the
 * coefficient is computed (at Hello / Configure, never in the control path) so that it keeps
 * 29-30 significant bits whatever its magnitude: 4e-4 rad/N per step is Q41, a gain of 128 V
 * per rad is Q22. Applying one in the control path is one 32 x 32 -> 64 multiply and one shift
 * by (coef.q + signal Q - result Q): exactly an IQmath _IQNmpy with a per-coefficient N. The
 * design header's own coefficients (K_D etc.) are coefficients in this sense with the
 * header's QBITS.
 *
 * Portability (C28x: 16-bit int, 16-bit char): every shifted value is int64_t/uint64_t, so
 * integer promotion never narrows; signed right shifts go through q_asr() (floor division by
 * 2^s, defined for negative values without relying on the implementation-defined >> of a
 * negative number); no left shift of a negative value (undefined in C99): multiply by 2^s.
 */
#ifndef WFW_Q_H
#define WFW_Q_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* Some C28x compiler modes lack `inline` in C99 mode; fall back to plain static. */
#if defined(__TI_COMPILER_VERSION__) && !defined(__cplusplus)
#define WQ_INLINE static __inline
#else
#define WQ_INLINE static inline
#endif

#define WQ_INT32_MAX ((int64_t)2147483647L)
#define WQ_INT32_MIN (-(int64_t)2147483647L - 1)

/** A coefficient: value = m / 2^q. |m| < 2^30 after normalisation (one spare bit). */
typedef struct {
    int32_t m;
    int_least16_t q;
} wq_coef;

/** Saturates an int64_t into int32_t (IQmath _IQsat). */
WQ_INLINE int32_t q_sat32(int64_t v)
{
    if (v > WQ_INT32_MAX) {
        return (int32_t)WQ_INT32_MAX;
    }
    if (v < WQ_INT32_MIN) {
        return (int32_t)WQ_INT32_MIN;
    }
    return (int32_t)v;
}

/** floor(v / 2^s) for 0 <= s <= 62, defined for negative v (an arithmetic shift). */
WQ_INLINE int64_t q_asr(int64_t v, int s)
{
    if (v >= 0) {
        return (int64_t)((uint64_t)v >> s);
    }
    /* -(floor((-v - 1) / 2^s)) - 1 == floor(v / 2^s); -v - 1 cannot overflow. */
    return -(int64_t)((uint64_t)(-(v + 1)) >> s) - 1;
}

/** 2^s as int64_t, 0 <= s <= 62. */
WQ_INLINE int64_t q_pow2(int s)
{
    return (int64_t)((uint64_t)1 << s);
}

/**
 * v / 2^s rounded to nearest (ties toward +inf), s may be <= 0 (then v * 2^-s, saturated at
 * +-2^62). The rounding shift of every product below.
 */
WQ_INLINE int64_t q_shr_round(int64_t v, int s)
{
    if (s > 62) {
        return 0;
    }
    if (s > 0) {
        int64_t half = q_pow2(s - 1);
        if (v > INT64_MAX - half) {
            return q_asr(v, s);
        }
        return q_asr(v + half, s);
    }
    if (s < 0) {
        int64_t lim = q_asr(q_pow2(62), -s);
        if (v > lim) {
            return q_pow2(62);
        }
        if (v < -lim) {
            return -q_pow2(62);
        }
        return v * q_pow2(-s);
    }
    return v;
}

/** round(a * b / 2^s), saturated: IQmath _IQNrmpy(a, b) with N = s (then _IQsat). */
WQ_INLINE int32_t q_mul(int32_t a, int32_t b, int s)
{
    return q_sat32(q_shr_round((int64_t)a * (int64_t)b, s));
}

/** Saturating a + b (the C28x's ADDL with overflow mode, or IQmath _IQsat(a + b)). */
WQ_INLINE int32_t q_add(int32_t a, int32_t b)
{
    return q_sat32((int64_t)a + (int64_t)b);
}

/** Saturating a - b. */
WQ_INLINE int32_t q_sub(int32_t a, int32_t b)
{
    return q_sat32((int64_t)a - (int64_t)b);
}

/** Saturating |a| (|INT32_MIN| -> INT32_MAX). */
WQ_INLINE int32_t q_abs(int32_t a)
{
    return q_sat32(a < 0 ? -(int64_t)a : (int64_t)a);
}

/** Converts x from Q xq to Q outq with rounding and saturation. */
WQ_INLINE int32_t q_conv(int64_t x, int xq, int outq)
{
    return q_sat32(q_shr_round(x, xq - outq));
}

/**
 * c * x for a signal x in Q xq, as an int64_t in Q accq (not saturated, not narrowed: for
 * accumulating dot products with guard bits). |c.m| < 2^31 and |x| < 2^31 so the product
 * itself never overflows.
 */
WQ_INLINE int64_t wq_term(wq_coef c, int32_t x, int xq, int accq)
{
    return q_shr_round((int64_t)c.m * (int64_t)x, (int)c.q + xq - accq);
}

/** c * x for a signal x in Q xq, rounded and saturated into Q outq. */
WQ_INLINE int32_t wq_apply(wq_coef c, int32_t x, int xq, int outq)
{
    return q_sat32(wq_term(c, x, xq, outq));
}

/* ---- coefficient construction (configuration time; wfw_q.c) ---------------------------- */

/** The coefficient of value v / 2^q (any int64_t v), normalised to |m| < 2^30. */
wq_coef wq_from_q(int64_t v, int q);
/** num / den (den != 0), rounded to about 30 significant bits, by integer long division. */
wq_coef wq_ratio(int64_t num, int64_t den);
/** a * b. */
wq_coef wq_mul(wq_coef a, wq_coef b);
/** -a. */
wq_coef wq_neg(wq_coef a);
/** The coefficient's value in Q outq, rounded and saturated. */
int32_t wq_to_q(wq_coef c, int outq);
/**
 * 1 - exp(-x) for x >= 0 (range reduction by halving, a 7-term series in Q56, and the
 * doubling k(2y) = 2 k(y) - k(y)^2), relative error ~1e-15 for x <= 64; 1 for x > 40.
 * (IQmath has _IQexp; the F2808 build may use this routine unchanged: it runs at Configure
 * time only.)
 */
wq_coef wq_one_minus_exp_neg(wq_coef x);

/* ---- trigonometry (CORDIC, wfw_q.c). IQmath: _IQ30sin, _IQ30cos, _IQ24atan2. ---------- */

/** sin and cos of theta (rad, Q24), results in Q30. */
void wq_sincos(int32_t theta_q24, int32_t *sin_q30, int32_t *cos_q30);
/** atan2(y, x) in rad, Q24, for any int32_t pair of the same Q; atan2(0, 0) = 0. */
int32_t wq_atan2(int32_t y, int32_t x);

#ifdef __cplusplus
}
#endif

#endif /* WFW_Q_H */
